"""Scripted experts for the RM65 tasks: privileged object poses, minimum-jerk TCP waypoints.

Each expert is a generator of actions (`_script`) that plans a few waypoints, moves between them
with minimum-jerk profiles at a per-episode speed, and re-plans from the observed object poses
where a stage can fail (a drifting push, a missed grasp). They act on `RM65Env.commanded_tcp_pose`
with the tool pointing down, so their actions are the delta poses a policy learns.
"""

from __future__ import annotations

from collections.abc import Iterator

import gymnasium as gym
import numpy as np

from kan_policy.envs.rm65.arm_env import TOOL_DOWN, RM65Env
from kan_policy.envs.rm65.motion import action_towards, minimum_jerk, move_steps
from kan_policy.envs.rm65.push_cup import CUP_RADIUS

OPEN, CLOSED = -1.0, 1.0
_PUSHER_HALF = 0.012  # m: half width of the closed finger pair (the pusher)


class _ScriptedExpert:
    """Base: ``expert(seed)`` with ``reset(env)`` and ``act(obs, env)`` (the `DemoPolicy` API)."""

    VERSION = "1"

    def __init__(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)
        self._actions: Iterator[np.ndarray] | None = None
        self._hold = np.zeros(7, dtype=np.float32)

    def reset(self, env: gym.Env) -> None:
        """Plans a new episode; ``env`` has just been reset."""
        self._actions = self._script(env.unwrapped)

    def act(self, obs: object, env: gym.Env) -> np.ndarray:
        """The next action (7,); holds still once the script is done."""
        if self._actions is None:
            raise RuntimeError("call reset(env) before act()")
        return next(self._actions, self._hold)

    def _script(self, env: RM65Env) -> Iterator[np.ndarray]:
        raise NotImplementedError

    def _move(
        self, env: RM65Env, end: np.ndarray, gripper: float, speed: float
    ) -> Iterator[np.ndarray]:
        """A minimum-jerk move of the commanded TCP to ``end`` (tool down)."""
        self._hold[6] = gripper
        start = env.commanded_tcp_pose()[0]
        for position in minimum_jerk(start, end, move_steps(start, end, speed, env.control_dt)):
            yield action_towards(env, position, TOOL_DOWN, gripper)

    def _wait(self, env: RM65Env, steps: int, gripper: float) -> Iterator[np.ndarray]:
        self._hold[6] = gripper
        for _ in range(steps):
            yield action_towards(env, env.commanded_tcp_pose()[0], TOOL_DOWN, gripper)


class PushCupExpert(_ScriptedExpert):
    """Push Cup: approach behind the cup, then push it along the cup-to-target line, steering.

    Per episode it draws the transit speed (0.10-0.16 m/s), pushing speed (0.04-0.07 m/s),
    hover height (0.14-0.17 m) and stand-off before the push; the push is closed-loop (the
    pusher follows the point behind the cup on the line to the target, so a drifting cup is
    steered back) and re-planned from above if the cup slips more than 2 cm off the pusher.
    """

    VERSION = "1"
    _PUSH_Z = 0.035  # m: TCP height while pushing (fingertips 2 cm above the table)

    def _script(self, env: RM65Env) -> Iterator[np.ndarray]:
        rng = self._rng
        speed, push_speed = rng.uniform(0.10, 0.16), rng.uniform(0.04, 0.07)
        hover, standoff = rng.uniform(0.14, 0.17), rng.uniform(0.035, 0.05)
        for _ in range(4):
            cup, target = env.data.body("cup").xpos[:2].copy(), env.target_position()
            direction = (target - cup) / max(np.linalg.norm(target - cup), 1e-9)
            behind = cup - direction * (CUP_RADIUS + _PUSHER_HALF + standoff)
            yield from self._move(env, np.array([*behind, hover]), CLOSED, speed)
            yield from self._move(env, np.array([*behind, self._PUSH_Z]), CLOSED, speed)
            yield from self._push(env, push_speed)
            yield from self._move(
                env, env.commanded_tcp_pose()[0] + [0.0, 0.0, hover - self._PUSH_Z], CLOSED, speed
            )

    def _push(self, env: RM65Env, push_speed: float) -> Iterator[np.ndarray]:
        for k in range(200):
            cup, target = env.data.body("cup").xpos[:2].copy(), env.target_position()
            distance = float(np.linalg.norm(target - cup))
            if distance < 0.004:
                return
            direction = (target - cup) / distance
            tcp = env.commanded_tcp_pose()[0]
            offset = tcp[:2] - cup
            lateral = abs(direction[0] * offset[1] - direction[1] * offset[0])
            if lateral > 0.02 or float(offset @ direction) > 0:
                return  # the cup slipped off the pusher: re-plan from above
            contact = cup - direction * (CUP_RADIUS + _PUSHER_HALF)
            ramp = min(1.0, (k + 1) / 8)
            step = min(push_speed * env.control_dt * ramp, 0.5 * distance + 0.001)
            goal = contact + direction * step
            yield action_towards(env, np.array([*goal, self._PUSH_Z]), TOOL_DOWN, CLOSED)
