"""Batch simulation: scenarios run on the physics core far faster than real time.

A :class:`Scenario` is a pure description (duration, control period, setpoint
or torque waveform, controller gains, load); :func:`simulate` runs it on one
parameter set and returns a :class:`Trajectory` of arrays, and
:func:`simulate_many` runs many parameter sets through any
``concurrent.futures.Executor`` (local processes by default; a Dask or Ray
executor works the same).

Timing convention (identical to sim_node in lockstep mode): at t_k the
controller reads the state and the setpoint at t_k, and its command is held
over [t_k, t_k + dt].
"""

from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
import os
from typing import Any, Dict, List, Mapping, Optional, Sequence

from numba import njit
import numpy as np

from swg_actuator.control import law
from swg_actuator.control.parameters import (
    controller_for_gear, gains_vector, SETPOINT_SCHEMA, setpoint_vector)
from swg_actuator.control.signals import signal_value
from swg_actuator.model import dynamics as dyn
from swg_actuator.model.parameters import to_vector, validate
from swg_actuator import jit_cache

jit_cache.configure()  # before any @njit: a cache per kernel version

__all__ = ['Scenario', 'Trajectory', 'simulate', 'simulate_many', 'COLUMNS']

#: Columns of the recorded trajectory array.
COLUMNS = ('t', 'setpoint', 'setpoint_velocity', 'motor_angle', 'motor_velocity',
           'output_angle', 'output_velocity', 'motor_torque', 'gear_torque',
           'relative_angle', 'elastic_deflection', 'contact')
# Column indices the kernel writes, in COLUMNS order (Trajectory reads by name).
(_T, _REF, _VREF, _TM, _WM, _TO, _WO, _TQM, _TG, _DEL, _DE, _SIDE) = range(len(COLUMNS))


@dataclass(frozen=True)
class Scenario:
    """What to run: a closed-loop setpoint test or an open-loop torque excitation.

    Parameters
    ----------
    duration : float
        Simulated time (s).
    dt : float
        Control (and recording) period (s).
    mode : {'closed_loop', 'open_loop'}
        Closed loop: the controller tracks ``setpoint``.  Open loop: the motor
        torque (N·m, motor shaft) follows ``setpoint``'s waveform.
    setpoint : dict
        setpoint_node parameters (:data:`SETPOINT_SCHEMA` names).
    controller : dict
        controller_node parameters (:data:`CONTROLLER_SCHEMA` names).
        ``gear_ratio`` defaults to the gear's own ``gear.ratio``.
    load_torque : float
        Constant external load torque (N·m at the output).
    record_every : int
        Keep every n-th sample.
    """

    duration: float = 2.0
    dt: float = 1e-3
    mode: str = 'closed_loop'
    setpoint: Dict[str, Any] = field(default_factory=dict)
    controller: Dict[str, Any] = field(default_factory=dict)
    load_torque: float = 0.0
    record_every: int = 1

    def __post_init__(self):
        if self.mode not in ('closed_loop', 'open_loop'):
            raise ValueError(f"mode = {self.mode!r} refused: must be 'closed_loop' or "
                             "'open_loop'")
        if not (self.duration > 0.0 and self.dt > 0.0 and self.dt <= self.duration):
            raise ValueError('need 0 < dt <= duration')
        if self.record_every < 1:
            raise ValueError('record_every must be >= 1')

    def as_dict(self) -> Dict[str, Any]:
        """Plain dict (JSON-able)."""
        return asdict(self)


@dataclass
class Trajectory:
    """Recorded arrays of one run, one row per recorded control period."""

    data: np.ndarray
    values: Dict[str, Any]
    scenario: Scenario
    stats: Dict[str, float]

    def __getattr__(self, name: str) -> np.ndarray:
        if name in COLUMNS:
            return self.data[:, COLUMNS.index(name)]
        raise AttributeError(name)

    def __getstate__(self):
        return self.__dict__

    def __setstate__(self, state):
        self.__dict__.update(state)


@njit(cache=True, error_model='numpy')
def _run(x, p, gains, ctrl, sig, closed_loop, load, dt, n, every, out, stats):
    row = 0
    tm = 0.0
    for k in range(n + 1):
        t = k * dt
        ref, vref = signal_value(sig, t)
        if closed_loop:
            i = p[dyn.P_RATIO]
            fb, fbv = law.feedback(gains, i * x[dyn.X_TI], i * x[dyn.X_WI],
                                   x[dyn.X_TO], x[dyn.X_WO])
            cmd = law.controller_update(ctrl, gains, ref, vref, fb, fbv, dt)
        else:
            cmd = ref
        tlim = p[dyn.P_TLIM]
        tm = min(max(cmd, -tlim), tlim)
        if k % every == 0:
            delta, de, side = dyn.deflection(x, p)
            out[row, _T] = t
            out[row, _REF] = ref
            out[row, _VREF] = vref
            out[row, _TM] = p[dyn.P_RATIO] * x[dyn.X_TI]
            out[row, _WM] = p[dyn.P_RATIO] * x[dyn.X_WI]
            out[row, _TO] = x[dyn.X_TO]
            out[row, _WO] = x[dyn.X_WO]
            out[row, _TQM] = tm
            out[row, _TG] = dyn.mesh_torque(x, p)
            out[row, _DEL] = delta
            out[row, _DE] = de
            out[row, _SIDE] = side
            row += 1
        if k < n:
            dyn.advance(x, p, cmd, load, dt, stats)
    return row


def _controller_values(scenario: Scenario, values: Mapping[str, Any]) -> Dict[str, Any]:
    return controller_for_gear(values, scenario.controller)


def simulate(values: Optional[Mapping[str, Any]], scenario: Scenario,
             state=None) -> Trajectory:
    """Run ``scenario`` on parameter set ``values`` (partial sets use defaults).

    Returns
    -------
    Trajectory
        Arrays named by :data:`COLUMNS`; motor torque is the applied one.
    """
    full = validate(values or {}, dt=scenario.dt)   # refuses what it cannot step
    p = to_vector(full)
    gains = gains_vector(_controller_values(scenario, full))
    sig = setpoint_vector(SETPOINT_SCHEMA.validate(scenario.setpoint))
    n = int(round(scenario.duration / scenario.dt))
    rows = n // scenario.record_every + 1
    out = np.zeros((rows, len(COLUMNS)))
    x = np.zeros(dyn.N_STATE) if state is None else np.array(state, dtype=float)
    stats = np.zeros(dyn.N_STATS)
    used = _run(x, p, gains, law.new_controller_state(), sig,
                scenario.mode == 'closed_loop', float(scenario.load_torque),
                float(scenario.dt), n, scenario.record_every, out, stats)
    return Trajectory(out[:used], full, scenario,
                      {'substeps': stats[dyn.S_SUBSTEPS], 'events': stats[dyn.S_EVENTS],
                       'unlocated': stats[dyn.S_UNLOCATED], 'capped': stats[dyn.S_CAPPED]})


def _simulate_item(item):
    values, scenario = item
    return simulate(values, scenario)


def simulate_many(values_list: Sequence[Mapping[str, Any]], scenario: Scenario,
                  executor: Optional[Executor] = None, chunksize: int = 8) -> List[Trajectory]:
    """Run ``scenario`` for every parameter set, in parallel.

    Parameters
    ----------
    values_list : sequence of mappings
        Parameter sets; each is validated before any work starts.
    executor : concurrent.futures.Executor, optional
        Where work items run; default a ProcessPoolExecutor over all cores.
        Each work item is a pure function of (parameters, scenario).
    """
    checked = [validate(v, dt=scenario.dt) for v in values_list]
    items = [(v, scenario) for v in checked]
    if executor is None:
        workers = min(len(items), os.cpu_count() or 1)
        if workers <= 1:
            return [_simulate_item(it) for it in items]
        with ProcessPoolExecutor(max_workers=workers) as pool:
            return list(pool.map(_simulate_item, items, chunksize=chunksize))
    # Executor.map takes chunksize; process pools batch work items with it, thread
    # pools ignore it.
    return list(executor.map(_simulate_item, items, chunksize=chunksize))
