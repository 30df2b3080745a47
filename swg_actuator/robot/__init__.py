"""Robots of strain-wave joints: their specification and their URDF description (no ROS)."""
