"""Scripted ``ph`` experts for robomimic's Lift and Can on privileged simulator state.

One proficient, consistent "operator" (robomimic's *ph*, proficient-human, data): minimum-jerk
waypoints computed from the object's true pose (`kan_policy.envs.robomimic.waypoints`), a wait
until the end effector is within tolerance before it descends to grasp and before it places,
and per-episode variation drawn from the expert's seed: every segment's duration x U(0.85,
1.15) and the approach heights. Unlike human teleoperation the motion has no hesitation, no
re-grasps and no path noise beyond the controller's own lag; the experts see poses that the
policy's observation also contains (object pose, end-effector pose), so the data is learnable.

Use: ``expert = CanExpert(seed); expert.reset(env); action = expert.act(obs, env)`` on a
:class:`~kan_policy.envs.robomimic.env.RobomimicEnv` (through any wrappers).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from scipy.spatial.transform import Rotation

from kan_policy.envs.robomimic.waypoints import (
    CLOSE,
    OPEN,
    Phase,
    WaypointTracker,
    nearest_symmetric_yaw,
    yaw_rotation,
)

TIMING_JITTER = 0.15  # segment durations x U(1 - j, 1 + j)
GRASP_TOLERANCE = 0.006  # m: descend-to-grasp wait
APPROACH_TOLERANCE = 0.01  # m: wait above the object
#: m: wait above the goal (a carried can sags the OSC's tracking by ~1-2 cm)
PLACE_TOLERANCE = 0.02


def _body_pose(robosuite_env: Any, body_id: int) -> tuple[np.ndarray, Rotation]:
    data = robosuite_env.sim.data
    w, x, y, z = data.body_xquat[body_id]  # MuJoCo: (w, x, y, z)
    return np.array(data.body_xpos[body_id]), Rotation.from_quat([x, y, z, w])


def _up(height: float) -> np.ndarray:
    """A vertical offset (3,) m."""
    return np.array([0.0, 0.0, height])


def _heading(rotation: Rotation) -> float:
    """Yaw (rad) of a frame's x axis projected on the table."""
    x_axis = rotation.as_matrix()[:, 0]
    return float(np.arctan2(x_axis[1], x_axis[0]))


def _eef_pose(robosuite_env: Any) -> tuple[np.ndarray, Rotation]:
    """Position (3,) m and orientation of the grip site."""
    site = robosuite_env.robots[0].eef_site_id["right"]
    data = robosuite_env.sim.data
    return np.array(data.site_xpos[site]), Rotation.from_matrix(data.site_xmat[site].reshape(3, 3))


class _ScriptedExpert:
    """Shared reset/act of the experts: build the plan at reset, track it every step."""

    VERSION = "1"

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self._tracker: WaypointTracker | None = None

    def reset(self, env: gym.Env) -> None:
        """Plans the episode from the env's state just after reset."""
        robosuite_env = env.unwrapped.robosuite_env
        self._tracker = WaypointTracker(self.plan(robosuite_env, _eef_pose(robosuite_env)[1]))

    def act(self, obs: dict[str, np.ndarray], env: gym.Env) -> np.ndarray:
        """The action ``(7,)`` for ``obs`` (the env's dict observation)."""
        if self._tracker is None:
            raise RuntimeError(f"{type(self).__name__}.act called before reset(env)")
        robosuite_env = env.unwrapped.robosuite_env
        # The grip site's frame, which the OSC controls (`robot0_eef_quat` is a frame turned by
        # π/2 about the gripper's axis: mixing the two would turn the gripper by π/2).
        return self._tracker.act(obs["robot0_eef_pos"], _eef_pose(robosuite_env)[1], robosuite_env)

    def plan(self, robosuite_env: Any, start: Rotation) -> list[Phase]:
        """The episode's phases; ``start`` is the gripper's orientation at reset."""
        raise NotImplementedError

    def _duration(self, nominal: float) -> float:
        return nominal * self.rng.uniform(1.0 - TIMING_JITTER, 1.0 + TIMING_JITTER)


class LiftExpert(_ScriptedExpert):
    """Lift: hover above the cube, wait, descend to its centre, wait, close, lift 15 cm.

    The gripper's yaw is aligned to the nearest of the cube's 4 symmetric yaws.
    """

    def plan(self, robosuite_env: Any, start: Rotation) -> list[Phase]:
        """See the class docstring."""
        cube = robosuite_env.cube_body_id
        _, cube_rot = _body_pose(robosuite_env, cube)
        yaw = nearest_symmetric_yaw(_heading(cube_rot) - _heading(start), 0.0, np.pi / 2)
        grasp_rot = yaw_rotation(yaw) * start
        hover = self.rng.uniform(0.06, 0.10)

        def above(env: Any) -> tuple[np.ndarray, Rotation]:
            return _body_pose(env, cube)[0] + _up(hover), grasp_rot

        def at_cube(env: Any) -> tuple[np.ndarray, Rotation]:
            return _body_pose(env, cube)[0] + _up(-0.005), grasp_rot

        def lifted(env: Any) -> tuple[np.ndarray, Rotation]:
            return _body_pose(env, cube)[0] + _up(0.15), grasp_rot

        return [
            Phase("approach", above, self._duration(1.2), OPEN, APPROACH_TOLERANCE),
            Phase("descend", at_cube, self._duration(0.8), OPEN, GRASP_TOLERANCE),
            Phase("grasp", at_cube, self._duration(0.5), CLOSE, freeze=True),
            Phase("lift", lifted, self._duration(1.2), CLOSE, freeze=True),
        ]


class CanExpert(_ScriptedExpert):
    """Can: hover above the can, wait, descend, wait, close, lift, carry, lower, open, withdraw.

    It carries the can at a randomised height to above the centre of its target quadrant, waits
    there, lowers it into the bin and withdraws upwards (success needs the gripper away).
    """

    def plan(self, robosuite_env: Any, start: Rotation) -> list[Phase]:
        """See the class docstring."""
        can = robosuite_env.obj_body_id[robosuite_env.obj_to_use]
        goal = np.array(robosuite_env.target_bin_placements[robosuite_env.object_id])
        carry_z = goal[2] + self.rng.uniform(0.17, 0.22)
        hover = self.rng.uniform(0.08, 0.12)

        def above(env: Any) -> tuple[np.ndarray, Rotation]:
            return _body_pose(env, can)[0] + _up(hover), start

        def at_can(env: Any) -> tuple[np.ndarray, Rotation]:
            # 1 cm above the can's centre: lower, the fingertips meet the bin floor
            return _body_pose(env, can)[0] + _up(0.01), start

        def raised(env: Any) -> tuple[np.ndarray, Rotation]:
            position = _body_pose(env, can)[0]
            return np.array([position[0], position[1], carry_z]), start

        def over_goal(env: Any) -> tuple[np.ndarray, Rotation]:
            return np.array([goal[0], goal[1], carry_z]), start

        def in_bin(env: Any) -> tuple[np.ndarray, Rotation]:
            return goal + _up(0.13), start

        def withdrawn(env: Any) -> tuple[np.ndarray, Rotation]:
            return goal + _up(0.2), start

        return [
            Phase("approach", above, self._duration(1.2), OPEN, APPROACH_TOLERANCE),
            Phase("descend", at_can, self._duration(0.8), OPEN, GRASP_TOLERANCE),
            Phase("grasp", at_can, self._duration(0.5), CLOSE, freeze=True),
            Phase("lift", raised, self._duration(0.8), CLOSE, freeze=True),
            Phase("carry", over_goal, self._duration(1.4), CLOSE, PLACE_TOLERANCE),
            # The quadrant lies at the edge of the arm's reach, where the OSC sags by 2-3 cm
            # with the can: no wait, the can drops from a few cm into the bin.
            Phase("lower", in_bin, self._duration(0.7), CLOSE),
            Phase("release", in_bin, self._duration(0.3), OPEN),
            Phase("withdraw", withdrawn, self._duration(0.8), OPEN),
        ]
