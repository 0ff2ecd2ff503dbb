"""Targets that make Push-T's PD-driven agent follow a desired path (feed-forward tracking).

The agent is a kinematic body driven towards the target by a PD law (k_p = 100, k_v = 20,
semi-implicit Euler at 100 Hz, 10 substeps per action). Contacts never act on a kinematic
body, so its motion is exactly linear in the targets: per control step and per axis,
``x_{k+1} = A x_k + B u_k`` with ``x = (position, velocity)``. Commanding the path itself
lags it by about two control steps at speed (tens of px on a fast approach, which cuts
corners into the T); solving for the targets removes the lag.
"""

from __future__ import annotations

import numpy as np

from kan_policy.envs.pusht.env import K_P, K_V, N_SUBSTEPS, SIM_DT

# Longest path (control steps) one solve handles (an approach across the table takes ~40).
_MAX_STEPS = 256


def _control_step_model() -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of one control step (10 substeps), per axis, as `PushTEnv._simulate` runs it."""
    # One substep: v' = v + dt (k_p (u - p) - k_v v);  p' = p + dt v'.
    sub_a = np.array(
        [[1 - SIM_DT**2 * K_P, SIM_DT * (1 - SIM_DT * K_V)], [-SIM_DT * K_P, 1 - SIM_DT * K_V]]
    )
    sub_b = np.array([SIM_DT**2 * K_P, SIM_DT * K_P])
    a, b = np.eye(2), np.zeros(2)
    for _ in range(N_SUBSTEPS):
        a, b = sub_a @ a, sub_a @ b + sub_b
    return a, b


def _responses(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Position after ``k + 1`` steps: impulse response ``h[k]`` and free response ``free[k]``."""
    a, b = _control_step_model()
    impulse, free = np.zeros(n), np.zeros((n, 2))
    power = np.eye(2)
    for k in range(n):
        impulse[k] = (power @ b)[0]
        power = a @ power
        free[k] = power[0]
    return impulse, free


_IMPULSE, _FREE = _responses(_MAX_STEPS)


def tracking_targets(
    desired: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    previous: np.ndarray | None = None,
    smoothing: float = 0.3,
) -> np.ndarray:
    """Targets whose execution puts the agent on ``desired`` at each control step.

    Least squares over the whole path: position error at every step plus ``smoothing`` times
    the squared second difference of the target sequence, continued from ``previous`` so that
    a new path joins the targets already sent without a kink (0 gives exact tracking with
    large target swings on fast paths).

    Args:
        desired: ``(n, 2)`` agent positions (px) wanted after steps ``1..n``.
        position: ``(2,)`` agent position now (px).
        velocity: ``(2,)`` agent velocity now (px/s).
        previous: ``(m, 2)`` targets sent in the last ``m`` steps, oldest first (px), or None.
        smoothing: Weight of the targets' second difference (>= 0).

    Returns:
        ``(n, 2)`` float64 targets (px), one per step; not clipped to the workspace.
    """
    desired = np.asarray(desired, dtype=np.float64)
    if desired.ndim != 2 or desired.shape[1] != 2 or len(desired) == 0:
        raise ValueError(f"desired must have shape (n, 2) with n >= 1, got {desired.shape}")
    if not smoothing >= 0:
        raise ValueError(f"smoothing must be >= 0, got {smoothing!r}")
    n = len(desired)
    if n > _MAX_STEPS:
        raise ValueError(f"desired has {n} steps; at most {_MAX_STEPS} are supported")
    previous = np.zeros((0, 2)) if previous is None else np.asarray(previous, dtype=np.float64)
    if previous.ndim != 2 or previous.shape[1] != 2:
        raise ValueError(f"previous must have shape (m, 2), got {previous.shape}")
    m = len(previous)
    lag = np.arange(n)[:, None] - np.arange(n)[None, :]
    response = np.where(lag >= 0, _IMPULSE[np.clip(lag, 0, None)], 0.0)
    free = _FREE[:n, :1] * np.asarray(position)[None] + _FREE[:n, 1:] * np.asarray(velocity)[None]
    if n + m < 3 or smoothing == 0:
        return np.linalg.solve(response, desired - free)
    # Second differences of [previous, targets]; the known previous targets move to the rhs.
    second_difference = np.diff(np.eye(n + m), 2, axis=0) * np.sqrt(smoothing)
    lhs = np.vstack([response, second_difference[:, m:]])
    rhs = np.vstack([desired - free, -second_difference[:, :m] @ previous])
    return np.linalg.lstsq(lhs, rhs, rcond=None)[0]
