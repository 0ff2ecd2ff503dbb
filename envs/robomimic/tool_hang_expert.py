"""Scripted ``ph`` expert for robomimic's Tool Hang: frame into the stand, tool onto its hook.

robosuite's ``ToolHang``: the stand (a base with a square mount, fixed; the mount at x = -0.08 m,
y = +0.045 m), the hook frame (an inverted L: a vertical bar with a grip and a pointed tip, a
horizontal bar with a 1.2 cm hook rising at its free end) lying flat at y ~ -0.24 m, and the tool
(a wrench: a handle with a grip between two rings, the larger one 21 mm inside) lying flat at
y ~ -0.22 m. Success (``ToolHang._check_success``): the frame's tip within 5 cm of the stand's
base with the vertical bar between the mount's walls, and the larger ring round the horizontal
bar, touching it, its centre within 6.75 mm of the bar's axis and more than 5 % of the bar's
length in from its free end, the gripper not touching the tool.

The plan (:class:`~kan_policy.envs.robomimic.waypoints.WaypointTracker` phases on privileged
poses, as in :mod:`~kan_policy.envs.robomimic.expert`):

1. **Frame.** Hover above the frame's grip, wait (1 cm), descend, wait (6 mm), close across the
   grip (the smaller of the two finger yaws); lift to 1.12 m; carry it over the mount while
   turning it upright, the bar's free end towards the robot (the gripper points +y); wait until
   the tip is within 2 mm of its goal 3 cm above the mount, lower it to 5 mm above, wait
   (2 mm), insert it in 2 s to the base's floor, wait (6 mm), open, back off 8 cm along the
   gripper's axis and rise, turning the gripper back to pointing down.
2. **Tool.** Hover above the tool's grip, wait, descend, wait, close across the handle (of the
   two finger yaws, the one that turns the wrist least over grasp and carry); lift; carry it
   flat (the gripper pointing down throughout) until the ring surrounds the hook from 3.5 cm
   above, the handle pointing out beyond the bar's end, wait (2 mm); lower the ring onto the
   bar round the hook, wait (2 mm); tilt the tool 15-20 deg handle-down about the ring while the
   ring moves 1.5 cm in from the bar's end; open and rise 8 cm along the gripper's axis. The
   released tool tips over the bar's end and hangs on the bar behind the hook.

Every target that carries an object follows the object's measured pose in the gripper (the tip,
the ring's centre and the bar's axis are read from the sim each step), so a frame or tool that
slips in the grasp is still placed by its own geometry; a tolerance wait gives up after 2 s.
Per-episode variation from the seed: every segment's duration x U(0.85, 1.15), the hover
height above the frame and the tool (U(6, 10) cm) and the tilt (U(15, 20) deg). Unlike human
data: no hesitation, no re-grasps or retries after a miss (a missed insertion or hang ends the
episode unsuccessfully; the collector keeps successes only), one fixed assembly yaw and tool
orientation, and the final hang is left to gravity rather than guided onto the bar. Typical
miss (~1 in 10): the released ring slides back onto the hook, too near the bar's end.

Use: ``expert = ToolHangExpert(seed); expert.reset(env); action = expert.act(obs, env)`` on
``KP/ToolHang-v0`` (delta actions; there is no absolute-action Tool Hang env).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from kan_policy.envs.robomimic.expert import (
    APPROACH_TOLERANCE,
    GRASP_TOLERANCE,
    _body_pose,
    _closing_heading,
    _eef_pose,
    _pointing_down,
    _ScriptedExpert,
    _site_pos,
    _up,
)
from kan_policy.envs.robomimic.waypoints import (
    CLOSE,
    OPEN,
    Phase,
    PoseTarget,
    minimum_jerk,
    yaw_rotation,
)

#: The assembled frame's axes in the stand's frame: upright, the bar from the corner to the hook
#: along -x (towards the robot); the gripper points +y while it inserts (measured: with the bar
#: turned by -45 or -90 deg the wrist meets its joint limits during the insertion).
FRAME_GOAL = Rotation.identity()
CARRY_Z = 1.12  # m: grip height while the frame is lifted (its tip clears the mount when upright)
RISE_Z = 1.15  # m: grip height after the frame's release, before the tool's approach
ALIGN_TOLERANCE = 0.002  # m: frame tip over the mount, ring over the hook
TOOL_LIFT_Z = 1.05  # m: grip height after the tool's grasp
ABOVE_HOOK = 0.035  # m: ring centre above the bar's axis while it is brought over the hook
#: m: ring centre from the hook's centre towards the corner (the ring's 21 mm opening then
#: still surrounds the 7.5 mm hook, ~0.3 mm from its outer face)
HOOK_INWARD = 0.0065
RING_CLEARANCE = 0.00125  # m: ring's underside above the bar's top when lowered
#: rad: range of the tilt (handle down) before the release, drawn per episode; measured on seeds
#: 0-29 with a fixed tilt: 15 deg 28/30, 20 deg 27/30, 25 deg 22/30 (0 deg: the ring stays
#: caught on the hook, too near the bar's end for success)
TILT = (np.radians(15.0), np.radians(20.0))
#: m: the ring centre's goal at the end of the tilt: from the bar's free end along the bar, and
#: above its axis
TILT_END = (0.015, 0.006)


def _holding(
    body: int, point: np.ndarray, goal: Callable[[Any], np.ndarray], rotation: Rotation
) -> PoseTarget:
    """Target: the grip that puts ``point`` (object frame) at ``goal(env)``, turned to ``rotation``.

    The object's measured pose in the gripper is kept (an object that slipped is still placed).
    """

    def target(env: Any) -> tuple[np.ndarray, Rotation]:
        eef_pos, eef_rot = _eef_pose(env)
        obj_pos, obj_rot = _body_pose(env, body)
        in_obj = obj_rot.inv().apply(eef_pos - obj_pos)
        return goal(env) + rotation.apply(in_obj - point), rotation * obj_rot.inv() * eef_rot

    return target


def _local(robosuite_env: Any, body: int, point: np.ndarray) -> np.ndarray:
    """World point (3,) -> the frame of ``body``."""
    position, rotation = _body_pose(robosuite_env, body)
    return rotation.inv().apply(point - position)


def _geom_pos(robosuite_env: Any, name: str) -> np.ndarray:
    sim = robosuite_env.sim
    return np.array(sim.data.geom_xpos[sim.model.geom_name2id(name)])


def _bar_point(along: float, lift: float) -> Callable[[Any], np.ndarray]:
    """A point ``along`` m from the bar's free end towards the corner, ``lift`` m above."""

    def point(env: Any) -> np.ndarray:
        end = _site_pos(env, "frame_hang_site")
        corner = _site_pos(env, "frame_intersection_site")
        return end + along * (corner - end) / np.linalg.norm(corner - end) + _up(lift)

    return point


def _backed(
    distance: float, height: float | None = None, rotation: Rotation | None = None
) -> PoseTarget:
    """Target: the gripper moved ``distance`` m back along its axis.

    Then raised or lowered to ``height`` and turned to ``rotation`` (None: as it is).
    """

    def target(env: Any) -> tuple[np.ndarray, Rotation]:
        eef_pos, eef_rot = _eef_pose(env)
        goal = eef_pos - eef_rot.apply([0.0, 0.0, distance])
        if height is not None:
            goal[2] = height
        return goal, eef_rot if rotation is None else rotation

    return target


class ToolHangExpert(_ScriptedExpert):
    """Tool Hang: insert the frame into the stand, then hang the tool on the frame's hook.

    See the module docstring for the phases, tolerances and per-episode variation.
    """

    def plan(self, robosuite_env: Any, start: Rotation) -> list[Phase]:
        """See the module docstring."""
        env = robosuite_env
        frame, tool = env.obj_body_id["frame"], env.obj_body_id["tool"]
        stand_rot = _body_pose(env, env.obj_body_id["stand"])[1]
        down = _pointing_down(start)
        closing = _closing_heading(env)
        hover = self.rng.uniform(0.06, 0.10)
        d = self._duration

        # --- frame -------------------------------------------------------------------------
        grip_local = _local(env, frame, _geom_pos(env, "frame_grip_frame"))
        tip_local = _local(env, frame, _site_pos(env, "frame_tip_site"))
        walls = np.mean([_geom_pos(env, f"stand_wall{i}") for i in range(4)], axis=0)
        sim = env.sim
        base = sim.model.geom_name2id("stand_base")
        base_top = float(sim.data.geom_xpos[base][2] + sim.model.geom_size[base][2])
        mount_top = float(_site_pos(env, "stand_mount_site")[2])
        frame_goal = stand_rot * FRAME_GOAL
        # fingers close along the frame's x (across the grip, which runs along its z)
        frame_x = _body_pose(env, frame)[1].apply([1.0, 0.0, 0.0])
        frame_turn = _nearest_turn(np.arctan2(frame_x[1], frame_x[0]) - closing)
        frame_grasp = yaw_rotation(frame_turn) * down

        def frame_grip(env: Any) -> tuple[np.ndarray, Rotation]:
            position, rotation = _body_pose(env, frame)
            return position + rotation.apply(grip_local), frame_grasp

        def above_frame(env: Any) -> tuple[np.ndarray, Rotation]:
            position, rotation = frame_grip(env)
            return position + _up(hover), rotation

        def frame_lifted(env: Any) -> tuple[np.ndarray, Rotation]:
            eef_pos, eef_rot = _eef_pose(env)
            return np.array([eef_pos[0], eef_pos[1], CARRY_Z]), eef_rot

        def tip_at(height: float) -> PoseTarget:
            goal = np.array([walls[0], walls[1], height])
            return _holding(frame, tip_local, lambda env: goal, frame_goal)

        frame_phases = [
            Phase("approach_frame", above_frame, d(1.4), OPEN, APPROACH_TOLERANCE),
            Phase("descend_frame", frame_grip, d(0.8), OPEN, GRASP_TOLERANCE),
            Phase("grasp_frame", frame_grip, d(0.5), CLOSE, freeze=True),
            Phase("lift_frame", frame_lifted, d(0.8), CLOSE, freeze=True),
            Phase("carry_frame", tip_at(mount_top + 0.03), d(2.0), CLOSE, ALIGN_TOLERANCE),
            Phase("enter_mount", tip_at(mount_top + 0.005), d(0.6), CLOSE, ALIGN_TOLERANCE),
            Phase("insert", tip_at(base_top + 0.002), d(2.0), CLOSE, GRASP_TOLERANCE),
            Phase("release_frame", tip_at(base_top + 0.002), d(0.4), OPEN, freeze=True),
            Phase("back_off", _backed(0.08), d(0.8), OPEN, freeze=True),
            Phase("rise", _backed(0.0, RISE_Z, down), d(1.0), OPEN, freeze=True),
        ]

        # --- tool --------------------------------------------------------------------------
        tool_rot = _body_pose(env, tool)[1]
        ring_local = _local(env, tool, _site_pos(env, "tool_hole1_center"))
        hang_local = _local(env, frame, _site_pos(env, "frame_hang_site"))
        hook_local = _local(env, frame, _geom_pos(env, "frame_hook_frame"))
        # the hook's centre from the bar's free end along the bar (frame -x)
        hook_along = float(hang_local[0] - hook_local[0])
        bar_half = float(sim.model.geom_size[sim.model.geom_name2id("frame_horizontal_frame")][2])
        ring_half = float(sim.model.geom_size[sim.model.geom_name2id("tool_hole1_hc_0")][2])
        on_bar = bar_half + ring_half + RING_CLEARANCE  # ring centre over the bar's axis, lying
        over_hook = hook_along + HOOK_INWARD
        # flat, its handle pointing from the ring out beyond the bar's free end
        flat = frame_goal * Rotation.from_euler("z", np.pi)
        # handle down about the horizontal axis across the bar (the frame's y)
        tilt = self.rng.uniform(*TILT)
        tilted = frame_goal * Rotation.from_euler("y", -tilt) * frame_goal.inv() * flat
        # fingers close across the handle (along the tool's y); of the two such grasps the one
        # that turns the wrist least over the grasp and the carry together
        tool_x = tool_rot.apply([1.0, 0.0, 0.0])
        turn = _nearest_turn(np.arctan2(tool_x[1], tool_x[0]) + np.pi / 2 - closing)
        carry_turn = float((flat * tool_rot.inv()).as_rotvec()[2])
        turn = min(
            (turn, turn - np.copysign(np.pi, turn)),
            key=lambda t: max(abs(t), abs(t + carry_turn)),
        )
        tool_grasp = yaw_rotation(turn) * down

        def tool_grip(env: Any) -> tuple[np.ndarray, Rotation]:
            return _body_pose(env, tool)[0], tool_grasp

        def above_tool(env: Any) -> tuple[np.ndarray, Rotation]:
            return _body_pose(env, tool)[0] + _up(hover), tool_grasp

        def tool_lifted(env: Any) -> tuple[np.ndarray, Rotation]:
            eef_pos, eef_rot = _eef_pose(env)
            return np.array([eef_pos[0], eef_pos[1], TOOL_LIFT_Z]), eef_rot

        def ring_over_hook(lift: float) -> PoseTarget:
            return _holding(tool, ring_local, _bar_point(over_hook, lift), flat)

        # The tilt turns the tool about its ring; the tracker interpolates the grip's pose, which
        # lies a handle's length from the ring: the path offset keeps the ring on its straight
        # line (else it would rise off the hook midway).
        ring_path: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        turning = Slerp([0.0, 1.0], Rotation.concatenate([flat, tilted]))

        def tilt_target(env: Any) -> tuple[np.ndarray, Rotation]:
            start = _bar_point(over_hook, on_bar)(env)
            end = _bar_point(TILT_END[0], TILT_END[1])(env)
            ring_path["ring"] = (start, end)
            return _holding(tool, ring_local, lambda env: end, tilted)(env)

        def tilt_offset(tau: float) -> np.ndarray:
            if "ring" not in ring_path:
                return np.zeros(3)
            start, end = ring_path["ring"]
            p = minimum_jerk(tau)
            grip_start = start - flat.apply(ring_local)
            grip_end = end - tilted.apply(ring_local)
            grip = start + p * (end - start) - turning(p).apply(ring_local)
            return grip - (grip_start + p * (grip_end - grip_start))

        tool_phases = [
            Phase("approach_tool", above_tool, d(1.6), OPEN, APPROACH_TOLERANCE),
            Phase("descend_tool", tool_grip, d(0.8), OPEN, GRASP_TOLERANCE),
            Phase("grasp_tool", tool_grip, d(0.5), CLOSE, freeze=True),
            Phase("lift_tool", tool_lifted, d(0.6), CLOSE, freeze=True),
            Phase("carry_tool", ring_over_hook(ABOVE_HOOK), d(2.0), CLOSE, ALIGN_TOLERANCE),
            Phase("lower_tool", ring_over_hook(on_bar), d(1.0), CLOSE, ALIGN_TOLERANCE),
            Phase(
                "tilt_tool",
                tilt_target,
                d(2.0),
                CLOSE,
                GRASP_TOLERANCE,
                freeze=True,
                path_offset=tilt_offset,
            ),
            Phase("release_tool", tilt_target, d(0.4), OPEN, freeze=True),
            Phase("retreat", _backed(0.08), d(0.8), OPEN, freeze=True),
        ]
        return frame_phases + tool_phases


def _nearest_turn(turn: float) -> float:
    """``turn`` (rad) mod pi into [-pi/2, pi/2]: the smaller of the two symmetric grasp yaws."""
    return float((turn + np.pi / 2) % np.pi - np.pi / 2)
