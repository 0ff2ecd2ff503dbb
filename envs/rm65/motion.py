"""Minimum-jerk TCP paths and the delta-pose actions that follow them (for the scripted experts)."""

from __future__ import annotations

import numpy as np

from kan_policy.envs.rm65.arm_env import MAX_TRANSLATION_STEP, TOOL_DOWN, RM65Env
from kan_policy.envs.rm65.controller import rotation_vector


def minimum_jerk(start: np.ndarray, end: np.ndarray, steps: int) -> list[np.ndarray]:
    """Positions after each of ``steps`` control steps of a minimum-jerk move ``start -> end``.

    The profile ``s(t) = 10 t^3 - 15 t^4 + 6 t^5`` starts and ends at rest (zero velocity and
    acceleration); the last entry is ``end``.
    """
    t = np.arange(1, steps + 1) / steps
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    return [start + si * (end - start) for si in s]


def move_steps(start: np.ndarray, end: np.ndarray, speed: float, control_dt: float) -> int:
    """Control steps of a minimum-jerk move at mean ``speed`` m/s (peak 1.875x, kept in bounds)."""
    distance = float(np.linalg.norm(np.asarray(end) - np.asarray(start)))
    peak_limited = 1.875 * distance / (0.9 * MAX_TRANSLATION_STEP)
    return max(2, int(np.ceil(max(distance / (speed * control_dt), peak_limited))))


def tool_down(yaw: float) -> np.ndarray:
    """The tool-down rotation (3, 3) turned by ``yaw`` rad about the base z axis."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ TOOL_DOWN


def tool_yaw(rotation: np.ndarray) -> float:
    """The yaw (rad) of a tool-down rotation (3, 3), the inverse of `tool_down`."""
    return float(np.arctan2(rotation[1, 0], rotation[0, 0]))


def action_towards(
    env: RM65Env, position: np.ndarray, rotation: np.ndarray, gripper: float
) -> np.ndarray:
    """The action (7,) that moves the commanded TCP pose to ``position``/``rotation``."""
    current, current_rotation = env.commanded_tcp_pose()
    action = np.concatenate(
        [position - current, rotation_vector(rotation @ current_rotation.T), [gripper]]
    )
    return np.clip(action, env.action_space.low, env.action_space.high).astype(np.float32)
