"""Gear physics: parameter schema, dynamics kernel, integrator, reference solver."""
