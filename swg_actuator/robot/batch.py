"""Batch runs of a robot: every joint in one kernel call per period, far faster than real time.

:func:`simulate_robot` runs a :class:`~swg_actuator.robot.spec.RobotSpec` through a
command schedule, the batch counterpart of sim_node's robot mode.  Timing
convention (identical to sim_node in lockstep): state k at t_k = k·dt is recorded,
then the commands scheduled at step k (what answered state k) are applied, then
the joints advance to t_{k+1}.  A lockstep ROS run whose received commands are
logged with the step they answered therefore replays here bit for bit, and a
trajectory sampled the way a controller samples it predicts the tracking of the
live loop.

Examples
--------
>>> from swg_actuator.robot.spec import single_joint_robot
>>> robot = single_joint_robot(command_interfaces=('position',))
>>> run = simulate_robot(robot, 0.5, 1e-3, [(0, [(0, 'position', 0.01)])])
>>> run.outputs.shape, run.names
((501, 1, 9), ('output_joint',))
"""

from dataclasses import dataclass
from typing import Iterable, List, Sequence, Tuple

import numpy as np

from swg_actuator.robot.simulator import RobotSimulator
from swg_actuator.robot.spec import RobotSpec

__all__ = ['RobotRun', 'simulate_robot', 'Command']

#: One command value: (joint index, interface, value), as CommandRouter.route returns.
Command = Tuple[int, str, float]


@dataclass
class RobotRun:
    """Recorded outputs of a robot run.

    Attributes
    ----------
    t : ndarray, shape (N,)
        State times (s).
    outputs : ndarray, shape (N, n, N_OUT)
        :func:`~swg_actuator.model.joints.joint_outputs` of every recorded state.
    names : tuple of str
        Joint names (axis 1 of ``outputs``).
    stats : ndarray, shape (n, 3)
        Per joint: RK4 substeps, located and unlocated regime changes.
    """

    t: np.ndarray
    outputs: np.ndarray
    names: Tuple[str, ...]
    stats: np.ndarray


def simulate_robot(spec: RobotSpec, duration: float, dt: float,
                   schedule: Iterable[Tuple[int, Sequence[Command]]],
                   record_every: int = 1, state=None) -> RobotRun:
    """Run ``spec`` for ``duration`` s in periods of ``dt`` with scheduled commands.

    Parameters
    ----------
    spec : RobotSpec
        The robot.
    duration, dt : float
        Simulated time and period (s); ``round(duration/dt)`` periods are taken.
    schedule : iterable of (int, sequence of Command)
        Step index k and the commands applied after state k (held until changed).
        Steps need not be sorted; several entries for one step apply in order.
    record_every : int
        Keep every n-th state.
    state : array_like, shape (n, N_STATE), optional
        Initial gear states.

    Raises
    ------
    ValueError
        For a non-positive ``dt``/``duration`` or ``record_every``, or a command
        naming a joint index or interface the robot does not have.
    """
    if not (dt > 0.0 and duration >= dt):
        raise ValueError(f'dt = {dt!r}, duration = {duration!r} refused: need 0 < dt <= '
                         'duration (s)')
    if record_every < 1:
        raise ValueError(f'record_every = {record_every!r} refused: must be >= 1')
    sim = RobotSimulator(spec, state)
    n_steps = int(round(duration / dt))
    by_step: dict = {}
    for k, commands in schedule:
        for j, interface, _ in commands:
            if not 0 <= j < sim.n or interface not in ('position', 'velocity', 'effort'):
                raise ValueError(f'command ({j}, {interface!r}) at step {k} refused: joints '
                                 f'0..{sim.n - 1}, interfaces position, velocity, effort')
        by_step.setdefault(int(k), []).extend(commands)
    rows: List[np.ndarray] = []
    times: List[float] = []
    for k in range(n_steps + 1):
        if k % record_every == 0:
            rows.append(sim.outputs().copy())
            times.append(k * dt)
        if k == n_steps:
            break
        for j, interface, value in by_step.get(k, ()):
            sim.set_command(j, interface, value)
        sim.step(dt)
    return RobotRun(np.array(times), np.array(rows), spec.names, sim.stats.copy())
