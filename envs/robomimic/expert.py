"""Scripted ``ph`` experts for robomimic's Lift, Can and Square on privileged simulator state.

One proficient, consistent "operator" (robomimic's *ph*, proficient-human, data): minimum-jerk
waypoints computed from the object's true pose (`kan_policy.envs.robomimic.waypoints`), a wait
until the end effector is within tolerance before it descends to grasp and before it places,
and per-episode variation drawn from the expert's seed: every segment's duration x U(0.85,
1.15) and the approach heights. Unlike human teleoperation the motion has no hesitation, no
re-grasps and no path noise beyond the controller's own lag (the ``mh`` experts of
:mod:`~kan_policy.envs.robomimic.mh_expert` add them to these plans); the experts see poses that the
policy's observation also contains (object pose, end-effector pose), so the data is learnable.

Use: ``expert = CanExpert(seed); expert.reset(env); action = expert.act(obs, env)`` on a
:class:`~kan_policy.envs.robomimic.env.RobomimicEnv` (through any wrappers), of either action
mode (``KP/Can-v0`` or ``KP/CanAbs-v0``): the same plan, as OSC deltas or as absolute poses.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from scipy.spatial.transform import Rotation

from kan_policy.envs.robomimic.task import ABSOLUTE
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


def _eef_pose(robosuite_env: Any, arm: int = 0) -> tuple[np.ndarray, Rotation]:
    """Position (3,) m and orientation of arm ``arm``'s grip site."""
    site = robosuite_env.robots[arm].eef_site_id["right"]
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
        absolute = env.unwrapped.action_mode == ABSOLUTE
        start = _eef_pose(robosuite_env)[1]
        self._tracker = WaypointTracker(self.plan(robosuite_env, start), absolute=absolute)

    def act(self, obs: dict[str, np.ndarray], env: gym.Env) -> np.ndarray:
        """The action ``(7,)`` for ``obs`` (the env's dict observation), in its action mode.

        A normalised OSC delta, or an absolute target pose (world frame) and gripper command.
        """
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


#: The square nut's hole and the peg are both squares: the nut fits the peg at any yaw mod π/2
#: (its handle sits outside the ring and breaks the symmetry only for the grasp).
SQUARE_PERIOD = np.pi / 2
NUT_ALIGN_TOLERANCE = 0.004  # m: wait above the peg (the hole clears the peg by ~7 mm a side)


def _site_pos(robosuite_env: Any, name: str) -> np.ndarray:
    sim = robosuite_env.sim
    return np.array(sim.data.site_xpos[sim.model.site_name2id(name)])


def _in_frame(pose: tuple[np.ndarray, Rotation], point: np.ndarray) -> np.ndarray:
    """``point`` (3,) world -> the frame ``pose`` (position, orientation)."""
    return pose[1].inv().apply(point - pose[0])


def _handle_grasp_point(robosuite_env: Any, nut: Any) -> np.ndarray:
    """The nut-frame point (3,) m where the fingers close on the nut's handle.

    From the nut's collision boxes: midway along the handle's axis between the outer edge of the
    ring and the handle's end, so that the fingers (2.7 cm wide) touch only the handle.
    """
    sim = robosuite_env.sim
    body = robosuite_env.obj_body_id[nut.name]
    pose = _body_pose(robosuite_env, body)
    handle = _in_frame(pose, _site_pos(robosuite_env, nut.important_sites["handle"]))
    axis = handle / np.linalg.norm(handle)
    handle_end, ring_edge, nearest = 0.0, 0.0, np.inf
    for geom in np.flatnonzero(sim.model.geom_bodyid == body):
        centre = _in_frame(pose, sim.data.geom_xpos[geom])
        geom_axes = pose[1].inv().as_matrix() @ sim.data.geom_xmat[geom].reshape(3, 3)
        extent = float(centre @ axis + np.abs(axis @ geom_axes) @ sim.model.geom_size[geom])
        distance = float(np.linalg.norm(centre - handle))
        if distance < 1e-6:  # the handle's box (its site sits at the box centre)
            handle_end = max(handle_end, extent)
        else:
            ring_edge = max(ring_edge, extent)
        nearest = min(nearest, distance)
    if nearest > 1e-6 or not 0.0 < ring_edge < handle_end:
        raise RuntimeError("unexpected square-nut geometry: no handle box outside the ring")
    return axis * (ring_edge + handle_end) / 2.0 + handle - axis * (handle @ axis)


def _pointing_down(rotation: Rotation) -> Rotation:
    """``rotation`` turned the least that points its z axis (the gripper's) straight down."""
    z_axis = rotation.as_matrix()[:, 2]
    axis = np.cross(z_axis, [0.0, 0.0, -1.0])
    angle = float(np.arctan2(np.linalg.norm(axis), -z_axis[2]))
    if angle < 1e-9:
        return rotation
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle) * rotation


def _closing_heading(robosuite_env: Any, arm: int = 0) -> float:
    """Yaw (rad) of the line between arm ``arm``'s finger pads (the fingers close along it)."""
    gripper = robosuite_env.robots[arm].gripper["right"]
    sim = robosuite_env.sim
    pads = [
        sim.data.geom_xpos[sim.model.geom_name2id(gripper.important_geoms[name][0])]
        for name in ("left_fingerpad", "right_fingerpad")
    ]
    line = pads[0] - pads[1]
    return float(np.arctan2(line[1], line[0]))


class SquareExpert(_ScriptedExpert):
    """Square: grasp the nut's handle, lift, carry it over the peg turned square to it, lower.

    The nut's goal yaw is the nearest (to its yaw at reset) of the 3 yaws, mod π/2, in which its
    square hole fits the square peg and its handle does not point away from the robot (there the
    stretched arm drifts ~1 cm while it lowers); the nut turns by at most π/2. The gripper points
    straight down, turned so that the fingers close across the handle (of the two such grasps, π
    apart, the one that turns the wrist least over grasp and carry together). It hovers above the
    handle's free part (midway between the ring and the handle's end), waits, descends, waits,
    closes and lifts the nut vertically until its bottom clears the peg's top by a randomised
    margin. It carries the nut over the peg while turning it to the goal yaw, waits until the
    nut's centre is within 4 mm of the peg's axis, lowers it to 5 mm above the peg's top, waits
    again, lowers it round the peg to 1 cm above the table, opens and withdraws upwards (with
    ``terminate_on_success`` the episode ends while it lowers: the nut is round the peg and the
    grasp lies 6 cm from the nut's centre). The carry and lowering targets follow the nut's
    measured pose in the gripper every step, so a nut that turns or slips in the grasp is still
    centred on the peg. Geometry (handle, ring, peg top, table height) is read from the sim.
    """

    def plan(self, robosuite_env: Any, start: Rotation) -> list[Phase]:
        """See the class docstring."""
        nut = robosuite_env.nuts[robosuite_env.nut_id]
        body = robosuite_env.obj_body_id[nut.name]
        peg_body = (robosuite_env.peg1_body_id, robosuite_env.peg2_body_id)[robosuite_env.nut_id]
        peg_pos, peg_rot = _body_pose(robosuite_env, peg_body)
        sim = robosuite_env.sim
        peg_geom = np.flatnonzero(sim.model.geom_bodyid == peg_body)[0]
        peg_top = peg_pos[2] + sim.model.geom_size[peg_geom][2]
        nut_geoms = np.flatnonzero(sim.model.geom_bodyid == body)
        nut_half_height = float(sim.model.geom_size[nut_geoms, 2].max())
        table_z = float(robosuite_env.table_offset[2])
        grasp_local = _handle_grasp_point(robosuite_env, nut)

        nut_rot = _body_pose(robosuite_env, body)[1]
        handle_axis = nut_rot.apply(grasp_local)
        handle_heading = float(np.arctan2(handle_axis[1], handle_axis[0]))
        # The nut's goal yaw (mod π/2 it fits the peg): the nearest of the 3 whose handle does not
        # point away from the robot (there the stretched arm drifts by ~1 cm while it lowers).
        base = np.array(robosuite_env.robots[0].base_pos)
        nut_yaw = _heading(nut_rot)
        goals = [_heading(peg_rot) + k * SQUARE_PERIOD for k in range(4)]
        reach = [
            np.linalg.norm((peg_pos + yaw_rotation(g - nut_yaw).apply(handle_axis) - base)[:2])
            for g in goals
        ]
        goals.pop(int(np.argmax(reach)))
        goal_yaw = min(
            (nearest_symmetric_yaw(g, nut_yaw, 2 * np.pi) for g in goals),
            key=lambda g: abs(g - nut_yaw),
        )
        nut_turn = goal_yaw - nut_yaw
        # Fingers close across the handle (the closing line perpendicular to its axis); of the
        # two such grasps, the one that turns the wrist least over grasp and carry together.
        turn = nearest_symmetric_yaw(
            handle_heading + np.pi / 2 - _closing_heading(robosuite_env), 0.0, np.pi
        )
        turn = min(
            (turn, turn - np.copysign(np.pi, turn)),
            key=lambda t: max(abs(t), abs(t + nut_turn)),
        )
        # Straight down: the reset's tilt (~8 deg) carried to the nut's side of the table drives
        # the wrist against joint 7's limit.
        grasp_rot = yaw_rotation(turn) * _pointing_down(start)
        hover = self.rng.uniform(0.06, 0.10)
        clearance = self.rng.uniform(0.03, 0.05)  # nut bottom above the peg's top while carried
        carry_dz = peg_top + clearance + nut_half_height  # nut centre height while carried
        entry_dz = peg_top + nut_half_height + 0.005  # nut bottom 5 mm above the peg's top
        placed_dz = table_z + nut_half_height + 0.01  # nut centre height at the release

        def grasp_point(env: Any) -> np.ndarray:
            position, rotation = _body_pose(env, body)
            return position + rotation.apply(grasp_local)

        def above(env: Any) -> tuple[np.ndarray, Rotation]:
            return grasp_point(env) + _up(hover), grasp_rot

        def at_handle(env: Any) -> tuple[np.ndarray, Rotation]:
            return grasp_point(env) + _up(0.002), grasp_rot

        def lifted(env: Any) -> tuple[np.ndarray, Rotation]:
            eef_pos, eef_rot = _eef_pose(env)
            nut_z = _body_pose(env, body)[0][2]
            return eef_pos + _up(carry_dz - nut_z), eef_rot

        def over_peg(nut_z: float) -> Callable[[Any], tuple[np.ndarray, Rotation]]:
            def target(env: Any) -> tuple[np.ndarray, Rotation]:
                # the gripper pose that puts the nut's centre at (peg x, peg y, nut_z), square
                eef_pos, eef_rot = _eef_pose(env)
                nut_pos, rot = _body_pose(env, body)
                yaw = nearest_symmetric_yaw(_heading(rot), goal_yaw, 2 * np.pi)
                turn_nut = yaw_rotation(goal_yaw - yaw)
                offset = turn_nut.apply(eef_pos - nut_pos)
                goal = np.array([peg_pos[0], peg_pos[1], nut_z])
                return goal + offset, turn_nut * eef_rot

            return target

        def withdrawn(env: Any) -> tuple[np.ndarray, Rotation]:
            eef_pos, eef_rot = _eef_pose(env)
            return np.array([eef_pos[0], eef_pos[1], peg_top + 0.1]), eef_rot

        return [
            Phase("approach", above, self._duration(1.4), OPEN, APPROACH_TOLERANCE),
            Phase("descend", at_handle, self._duration(0.8), OPEN, GRASP_TOLERANCE),
            Phase("grasp", at_handle, self._duration(0.5), CLOSE, freeze=True),
            Phase("lift", lifted, self._duration(0.8), CLOSE, freeze=True),
            Phase("carry", over_peg(carry_dz), self._duration(1.4), CLOSE, NUT_ALIGN_TOLERANCE),
            Phase("enter", over_peg(entry_dz), self._duration(0.6), CLOSE, NUT_ALIGN_TOLERANCE),
            Phase("lower", over_peg(placed_dz), self._duration(1.2), CLOSE, GRASP_TOLERANCE),
            Phase("release", over_peg(placed_dz), self._duration(0.3), OPEN, freeze=True),
            Phase("withdraw", withdrawn, self._duration(0.8), OPEN, freeze=True),
        ]
