"""Multi-joint kernel: every strain-wave joint of a robot, with its servo drive, in one call.

Arrays are stacked per joint (row j is joint j), so one compiled call advances
the whole robot by one simulator period h and the cost grows linearly with the
joint count::

    X  (n, N_STATE)        gear states [θ_i, ω_i, θ_o, ω_o, z] (output-referred)
    P  (n, N_PARAMS)       packed gear parameters (model.parameters.to_vector)
    D  (n, N_DRIVE)        packed drive vectors (control.drive.drive_vector)
    S  (n, N_DRIVE_STATE)  drive memory [I, T_m]
    U  (n, N_COMMAND)      commands at the joints [position, velocity, effort]
    L  (n,)                external load torque T_l at each output (N·m)

Within a period each joint's drive runs ``drive.substeps`` times; between drive
updates its motor torque is held and :func:`~swg_actuator.model.dynamics.advance`
integrates the gear exactly as for a single gear (regimes, contact events).

Coupling.  The joints are coupled only through ``L``: a rigid-body model of the
arm (pinocchio: the output sides' mass matrix, Coriolis and gravity terms) is to
supply each output's load torque per period from the previous state, and the
kernel's layout, one row per joint in URDF order, is what such a model indexes.
"""

from numba import njit
import numpy as np

from swg_actuator import jit_cache
from swg_actuator.control import drive
from swg_actuator.model import dynamics as dyn

jit_cache.configure()  # before any @njit: a cache per kernel version

__all__ = ['advance_joints', 'joint_outputs', 'step_joints', 'N_OUT', 'O_POSITION', 'O_VELOCITY',
           'O_EFFORT', 'O_MOTOR_POSITION', 'O_MOTOR_VELOCITY', 'O_MOTOR_TORQUE',
           'O_RELATIVE', 'O_DEFLECTION', 'O_SIDE']

# Columns of joint_outputs(): the output side (the robot joint), then the motor side.
(O_POSITION, O_VELOCITY, O_EFFORT, O_MOTOR_POSITION, O_MOTOR_VELOCITY, O_MOTOR_TORQUE,
 O_RELATIVE, O_DEFLECTION, O_SIDE) = range(9)
N_OUT = 9


@njit(cache=True, error_model='numpy')
def advance_joints(X, P, D, S, U, L, h, stats, applied):
    """Advance every joint by ``h`` seconds with its drive in the loop (arrays in place).

    Parameters
    ----------
    X, P, D, S, U, L : ndarray
        Stacked per joint, see the module docstring; X and S are updated.
    h : float
        Simulator period (s).
    stats : ndarray, shape (n, 3)
        Per joint, accumulates [substeps, located regime changes, unlocated changes].
    applied : ndarray, shape (n,)
        Receives the motor torque T_m (N·m, motor shaft) applied over the last drive
        period of each joint.
    """
    for j in range(X.shape[0]):
        x = X[j]
        p = P[j]
        sub = int(D[j, drive.D_SUBSTEPS])
        hd = h / sub
        for _ in range(sub):
            tm = drive.drive_torque(D[j], S[j], U[j], p[dyn.P_RATIO], p[dyn.P_TLIM],
                                    x[dyn.X_TI], x[dyn.X_WI], x[dyn.X_TO], x[dyn.X_WO], hd)
            applied[j] = dyn.advance(x, p, tm, L[j], hd, stats[j])


@njit(cache=True, error_model='numpy')
def joint_outputs(X, P, applied, out):
    """Fill ``out`` (n, N_OUT) with what the joints report, REP-103 units.

    Columns: θ_o (rad), ω_o (rad/s), T_g transmitted torque (N·m, output), θ_m = i·θ_i,
    ω_m = i·ω_i (motor shaft), T_m applied (N·m, motor shaft), relative angle
    Δ = θ_i − θ_o − e_TE, elastic deflection Δe (rad), contact side −1/0/+1.
    """
    for j in range(X.shape[0]):
        x = X[j]
        p = P[j]
        i = p[dyn.P_RATIO]
        delta, de, side = dyn.deflection(x, p)
        out[j, O_POSITION] = x[dyn.X_TO]
        out[j, O_VELOCITY] = x[dyn.X_WO]
        out[j, O_EFFORT] = dyn.mesh_torque(x, p)
        out[j, O_MOTOR_POSITION] = i * x[dyn.X_TI]
        out[j, O_MOTOR_VELOCITY] = i * x[dyn.X_WI]
        out[j, O_MOTOR_TORQUE] = applied[j]
        out[j, O_RELATIVE] = delta
        out[j, O_DEFLECTION] = de
        out[j, O_SIDE] = side


@njit(cache=True, error_model='numpy')
def step_joints(X, P, D, S, U, L, h, stats, applied, out, peak, lowest, inside):
    """One period of a real-time loop in one call: advance, report, track torque peaks.

    :func:`advance_joints`, then :func:`joint_outputs` into ``out``, then per joint
    peak_j = max(peak_j, |T_g|) (a NaN torque is no peak).  Returns how many joints
    need their torque-rating monitor this period: |T_g| > lowest_j (the joint's lowest
    rating, N·m) or ``inside[j]`` (the monitor is inside a rating band and must see
    the torque leave it).  One compiled call instead of four: right after a sleep, every
    Python-level operation costs about ten times its warm cost (measured on
    2026-12-15 on a 2-core machine: bench/bench_robot_loop.py, docs/ros_interface.md).
    """
    advance_joints(X, P, D, S, U, L, h, stats, applied)
    joint_outputs(X, P, applied, out)
    busy = 0
    for j in range(X.shape[0]):
        a = abs(out[j, O_EFFORT])
        if a > peak[j]:
            peak[j] = a
        if a > lowest[j] or inside[j]:
            busy += 1
    return busy


def empty_outputs(n: int) -> np.ndarray:
    """Return an (n, N_OUT) output array for :func:`joint_outputs`.

    Column-major (Fortran order), so that each column, and each block of adjacent
    columns (``out[:, O_POSITION:O_EFFORT + 1]``, the joint_states arrays), is one
    contiguous run of memory that a message can be filled from in one copy.
    """
    return np.zeros((n, N_OUT), order='F')
