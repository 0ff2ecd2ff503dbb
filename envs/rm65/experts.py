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

from kan_policy.envs.rm65.arm_env import MAX_ROTATION_STEP, TOOL_DOWN, RM65Env
from kan_policy.envs.rm65.give import PART_HALF, RECEPTACLE_HEIGHT
from kan_policy.envs.rm65.motion import (
    action_towards,
    minimum_jerk,
    move_steps,
    tool_down,
    tool_yaw,
)
from kan_policy.envs.rm65.push_cup import CUP_RADIUS
from kan_policy.envs.rm65.sort import BOX_WALL, OBJECT_HALF_SIZES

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
        self,
        env: RM65Env,
        end: np.ndarray,
        gripper: float,
        speed: float,
        yaw: float | None = None,
    ) -> Iterator[np.ndarray]:
        """A minimum-jerk move of the commanded TCP to ``end``, tool down, turning to ``yaw``."""
        self._hold[6] = gripper
        start, rotation = env.commanded_tcp_pose()
        start_yaw = tool_yaw(rotation)
        end_yaw = start_yaw if yaw is None else yaw
        steps = move_steps(start, end, speed, env.control_dt)
        steps = max(steps, int(np.ceil(abs(end_yaw - start_yaw) / (0.8 * MAX_ROTATION_STEP))))
        path = minimum_jerk(np.append(start, start_yaw), np.append(end, end_yaw), steps)
        for waypoint in path:
            yield action_towards(env, waypoint[:3], tool_down(waypoint[3]), gripper)

    def _wait(self, env: RM65Env, steps: int, gripper: float) -> Iterator[np.ndarray]:
        self._hold[6] = gripper
        for _ in range(steps):
            position, rotation = env.commanded_tcp_pose()
            yield action_towards(env, position, rotation, gripper)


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


class SortExpert(_ScriptedExpert):
    """Sort: a top grasp aligned with the object's yaw, a lift, a carry to the matching box, a drop.

    Per episode it draws the transit speed (0.10-0.16 m/s), hover height (0.13-0.16 m) and
    pauses; a grasp that does not hold the object after the lift is retried from above (up to
    3 times).
    """

    VERSION = "1"
    _SYMMETRY = {"cuboid": np.pi, "cube": np.pi / 2, "cylinder": None, "cone": None}
    _GRASP_Z = {"cone": 0.02}  # m, TCP height of the grasp where it is not the object centre

    def _script(self, env: RM65Env) -> Iterator[np.ndarray]:
        rng = self._rng
        speed, hover = rng.uniform(0.10, 0.16), rng.uniform(0.13, 0.16)
        shape = env.object_shape()
        for _ in range(3):
            position, quat = env.object_pose()
            yaw = self._grasp_yaw(shape, quat)
            grasp_z = self._GRASP_Z.get(shape, OBJECT_HALF_SIZES[shape][2])
            yield from self._move(env, np.array([*position[:2], hover]), OPEN, speed, yaw)
            yield from self._move(env, np.array([*position[:2], grasp_z]), OPEN, 0.6 * speed)
            yield from self._wait(env, int(rng.integers(4, 7)), CLOSED)
            yield from self._move(env, np.array([*position[:2], hover]), CLOSED, 0.6 * speed)
            if env.object_held():
                break
        box = env.target_box()
        yield from self._move(env, np.array([*box, hover]), CLOSED, speed)
        release_z = BOX_WALL + OBJECT_HALF_SIZES[shape][2] + rng.uniform(0.03, 0.045)
        yield from self._move(env, np.array([*box, release_z]), CLOSED, 0.6 * speed)
        yield from self._wait(env, int(rng.integers(4, 7)), OPEN)
        yield from self._move(env, np.array([*box, hover]), OPEN, speed)

    def _grasp_yaw(self, shape: str, quat: np.ndarray) -> float:
        period = self._SYMMETRY[shape]
        if period is None:
            return 0.0
        yaw = 2.0 * float(np.arctan2(quat[3], quat[0]))  # the object lies flat: a pure yaw
        return float((yaw + period / 2) % period - period / 2)


class GiveExpert(_ScriptedExpert):
    """Give: meet the moving hand above its receptacle, follow it down, let go, back off.

    It reads the hand's path (privileged) and aims every waypoint at where the hand will be
    when the TCP gets there: a minimum-jerk approach to a point above the receptacle, then
    tracking with a minimum-jerk descent to the release height, a release while tracking, and
    a retreat. Per episode it draws the approach speed (0.10-0.16 m/s), the approach height
    above the release height (0.04-0.07 m), the release clearance (0.5-1.5 cm) and the pauses.
    """

    VERSION = "1"

    def _script(self, env: RM65Env) -> Iterator[np.ndarray]:
        rng = self._rng
        speed, above = rng.uniform(0.10, 0.16), rng.uniform(0.04, 0.07)
        # TCP height over the receptacle floor at release: the part's bottom clears the rim.
        release = RECEPTACLE_HEIGHT + PART_HALF[2] + rng.uniform(0.005, 0.015)
        dt = env.control_dt
        start = env.commanded_tcp_pose()[0]
        now, lift = float(env.data.time), np.array([0.0, 0.0, release + above])
        steps = move_steps(start, env.hand_position(now) + lift, speed, dt)
        goal = env.hand_position(now + steps * dt) + lift
        for waypoint in minimum_jerk(start, goal, move_steps(start, goal, speed, dt)):
            yield action_towards(env, waypoint, TOOL_DOWN, CLOSED)
        descent = int(rng.integers(10, 16))
        heights = [release + above * (1 - s) for s in self._profile(descent)]
        heights += [release] * int(rng.integers(3, 6))
        grips = [CLOSED] * len(heights) + [OPEN] * int(rng.integers(8, 12))
        heights += [release] * (len(grips) - len(heights))
        heights += [release + above * s for s in self._profile(descent)]
        grips += [OPEN] * descent
        for height, grip in zip(heights, grips):
            self._hold[6] = grip
            target = env.hand_position(float(env.data.time) + dt) + np.array([0.0, 0.0, height])
            yield action_towards(env, target, TOOL_DOWN, grip)

    @staticmethod
    def _profile(steps: int) -> list[float]:
        """Minimum-jerk progress 0 -> 1 over ``steps`` steps."""
        return [float(p[0]) for p in minimum_jerk(np.zeros(1), np.ones(1), steps)]
