"""Compile (or load) every kernel a node calls at start, so that nodes start in seconds.

numba compiles a kernel at its first call and keeps it in the cache of
:mod:`swg_actuator.jit_cache`.  From a cold cache that first call is long:
the gear kernel (``model.dynamics.advance`` with its inlined loss regimes)
took 26 s of one core on a 2-core machine (measured on 2026-12-22), and
longer still while other work shares the cores.  A node that pays it at
start is silent for that time; the demo's processes pay it side by side.

:func:`warm` makes the calls the nodes make at start, with the same argument
types (numba keeps one compiled version per signature, so a call with other
types would compile something no node loads):

- sim_node, one gear: ``GearSimulator(values, dt).step(0, 0, dt)`` and
  ``deflection()`` (as ``GearPlant`` does);
- sim_node, a robot: ``RobotSimulator(spec)``'s ``outputs`` and ``step`` with
  and without ratings (as ``RobotPlant`` does), for one joint and for two;
- controller_node: ``law.feedback``, ``law.controller_update`` and
  ``signals.signal_value`` on the packed default gains and waveform;
- setpoint_node: ``signals.signal_value`` (the same kernel).

``make`` runs it once after installing (``python -m swg_actuator.jit_warm``);
a later run loads everything from the cache in about a second.
"""

import sys
import time

__all__ = ['warm', 'progress_printer', 'main', 'COMPILE_NOTICE_S']

#: A kernel load slower than this (s) was a compile (a warm load takes under a second):
#: then said, so that a first start's ~30 s of silence has a reason.
COMPILE_NOTICE_S = 3.0


def _gear():
    from swg_actuator.model.simulator import GearSimulator
    dt = 1e-3
    sim = GearSimulator({}, dt=dt)
    sim.step(0.0, 0.0, dt)
    sim.deflection()


def _robot():
    from swg_actuator.model.ratings import RatingBank
    from swg_actuator.robot.simulator import RobotSimulator
    from swg_actuator.robot.spec import JointSpec, RobotSpec, single_joint_robot, validate_joint
    v = validate_joint({})
    # One joint and two: a one-row output array is C- and Fortran-contiguous at once,
    # which numba types as C; more rows are Fortran only, another signature.
    for spec in (single_joint_robot(), RobotSpec('warm', (JointSpec('a', v), JointSpec('b', v)))):
        sim = RobotSimulator(spec)
        sim.outputs()
        sim.step(1e-3, RatingBank.for_values(sim.values))
        sim.step(1e-3)


def _controller():
    from swg_actuator.control import law
    from swg_actuator.control.parameters import (CONTROLLER_SCHEMA, gains_vector,
                                                 SETPOINT_SCHEMA, setpoint_vector)
    from swg_actuator.control.signals import signal_value
    gains = gains_vector(CONTROLLER_SCHEMA.validate({}))
    state = law.new_controller_state()
    fb, fb_vel = law.feedback(gains, 0.0, 0.0, 0.0, 0.0)
    ref, ref_vel = signal_value(setpoint_vector(SETPOINT_SCHEMA.validate({})), 0.0)
    law.controller_update(state, gains, ref, ref_vel, fb, fb_vel, 1e-3)


#: name: (what, call), in the order a user waits for them: the demo's gear first.
KERNELS = {
    'gear': ('gear simulator (sim_node)', _gear),
    'controller': ('controller law and setpoint signals (controller_node, setpoint_node)',
                   _controller),
    'robot': ('robot joints (sim_node with a robot_description)', _robot),
}


def warm(progress=None, only=tuple(KERNELS)):
    """Call the kernels of :data:`KERNELS` named in ``only``; return ``[(what, s), ...]``.

    ``progress(what, None)`` is called before each group and ``progress(what, seconds)``
    after it (for a line on the terminal while a cold cache compiles).
    """
    taken = []
    for what, call in (KERNELS[name] for name in only):
        if progress is not None:
            progress(what, None)
        t0 = time.perf_counter()
        call()
        taken.append((what, time.perf_counter() - t0))
        if progress is not None:
            progress(*taken[-1])
    return taken


def progress_printer(prefix: str):
    """Return a ``progress`` for :func:`warm` printing ``<prefix> <what> ... 1.2 s`` lines."""
    def say(what, seconds):
        if seconds is None:
            print(f'{prefix} {what} ...', end='', flush=True)
        else:
            print(f' {seconds:.1f} s', flush=True)
    return say


def main(argv=None) -> int:
    """Warm the cache, printing each group and its time; return the exit code."""
    from swg_actuator import jit_cache
    jit_cache.configure()
    from numba.core import config
    print(f'jit_warm: numba kernels in {config.CACHE_DIR} '
          '(compiled once per kernel version, loaded afterwards)', flush=True)
    t0 = time.perf_counter()
    warm(progress_printer('jit_warm:'))
    print(f'jit_warm: done in {time.perf_counter() - t0:.1f} s', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
