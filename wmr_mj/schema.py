"""The named layouts of the control loop, in one place: the observation array, the reference
row, the log row, the logged extras, the acceleration response, the loop's return codes.

Every component kernel (docs/api.md, "Fast controllers: the kernel contract") and both ways of
running the loop body (wmr_mj/body.py) index arrays by these names; nothing else encodes them.
Imports nothing of the project but the `jitable` mark: any module may use it.
"""

from __future__ import annotations

from wmr_mj.jitable import jitable

# The observation as an array (and the slots of plants.base.Observation, in this order). Wheel
# order is always (right, left). ar, al, tr, tl are of the step just taken.
OBS: tuple[str, ...] = ("t", "x", "y", "phi", "px", "py", "wr", "wl", "ar", "al", "tr", "tl")
T, X, Y, PHI, PX, PY, WR, WL, AR, AL, TR, TL = range(len(OBS))

# A row of the reference table: position, velocity and acceleration of P, then the tangent
# heading and its rate (trajectories.base.COLUMNS).
REF: tuple[str, ...] = ("x", "y", "vx", "vy", "ax", "ay", "psi", "psi_dot")
REF_X, REF_Y, REF_VX, REF_VY, REF_AX, REF_AY, REF_PSI, REF_PSI_DOT = range(len(REF))

# What a controller logs besides its torques, NaN where it has none: the IN of its last step
# and its estimate of the disturbance torque (N m) on each wheel.
EXTRAS: tuple[str, ...] = ("inertia_r", "inertia_l", "estimate_r", "estimate_l")
INERTIA_R, INERTIA_L, ESTIMATE_R, ESTIMATE_L = range(len(EXTRAS))

# The log: one row per control step, the state before it and what acted during it.
LOG_COLUMNS: tuple[str, ...] = ("t", "px", "py", "x", "y", "phi", "wr", "wl", "tau_r", "tau_l",
                                "dist_r", "dist_l", "in_r", "in_l")
(L_T, L_PX, L_PY, L_X, L_Y, L_PHI, L_WR, L_WL, L_TAU_R, L_TAU_L, L_DIST_R, L_DIST_L, L_IN_R,
 L_IN_L) = range(len(LOG_COLUMNS))
# The loop's buffer row: LOG_COLUMNS, then the estimate made at that step (right, left), which
# the loop aligns to the step it is of (controllers' `estimate_lag`).
ROW = len(LOG_COLUMNS) + 2
L_EST_R, L_EST_L = len(LOG_COLUMNS), len(LOG_COLUMNS) + 1


@jitable
def log_row(ob, tau_r: float, tau_l: float, dist_r: float, dist_l: float, x) -> tuple:
    """The buffer row of a step, in ROW order: LOG_COLUMNS from the observation `ob` before it,
    the torques and disturbance acting during it and the controller's extras `x`, then its
    estimate."""
    return (ob[T], ob[PX], ob[PY], ob[X], ob[Y], ob[PHI], ob[WR], ob[WL], tau_r, tau_l, dist_r,
            dist_l, x[INERTIA_R], x[INERTIA_L], x[ESTIMATE_R], x[ESTIMATE_L])


# Column groups of the log, as timeseries.npz names them.
LOG_GROUPS: dict[str, slice] = {
    "t": slice(L_T, L_T + 1), "p": slice(L_PX, L_PY + 1), "pose": slice(L_X, L_PHI + 1),
    "wheel_speed": slice(L_WR, L_WL + 1), "torque": slice(L_TAU_R, L_TAU_L + 1),
    "disturbance": slice(L_DIST_R, L_DIST_L + 1), "inertia": slice(L_IN_R, L_IN_L + 1),
}

# The acceleration response of a plant that closes the algebraic AFC loop: the wheel
# accelerations (a_r, a_l) = A (tau - tau0) + a0 that torques tau would give at this instant.
RESPONSE: tuple[str, ...] = ("a11", "a12", "a21", "a22", "a0_r", "a0_l", "tau0_r", "tau0_l")
RESPONSE_SIZE = len(RESPONSE)

# What a chunk of the loop body returns: it ran to the chunk's end, the plant's health check
# failed (the caller asks the plant why), the tracking error passed divergence.max_error, or the
# algebraic AFC loop found no torques within ALGEBRAIC_SOLVES solves.
DONE, UNHEALTHY, TOO_FAR, UNSOLVED = 0, 1, 2, 3
# Solves of the algebraic AFC loop within one step at most (Newton iterations on a plant whose
# response is affine only piecewise, MuJoCo's); past them the run ends, unsolved.
ALGEBRAIC_SOLVES = 8
# Slot of the loop's position array: the step being run (it outlives an exception in a step).
K = 0
