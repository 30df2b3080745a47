"""Parametric studies on the physics core: variants, per-run figures, Bode, article tables.

No ROS imports: everything here runs in plain Python processes (and in any
``concurrent.futures`` executor) on :func:`swg_actuator.scenario.simulate`.
"""
