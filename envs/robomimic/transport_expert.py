"""Scripted ``ph`` expert for robomimic's Transport: two arms, a lid, the trash and a hand-over.

robosuite's ``TwoArmTransport`` with ``env_configuration="opposed"``: arm 0 stands at y = -0.81 m
by the start bin (x = +0.2, y = -0.45: the lid on it, the hammer inside), arm 1 at y = +0.81 m by
the target bin (x = -0.2, y = +0.45: the trash cube inside) and the trash bin (x = +0.2,
y = +0.45). Success needs the hammer touching the target bin's floor and the cube touching the
trash bin's floor. Neither arm reaches the other table (measured: a grip site pointing down
reaches its target exactly up to 0.08 m short of the middle of the gap between the tables,
y = 0, and falls 1 cm short there), so the hammer is handed over in the air above the gap.

Each arm runs its own :class:`~kan_policy.envs.robomimic.waypoints.WaypointTracker` plan, built
from privileged simulator state like the one-arm experts (`kan_policy.envs.robomimic.expert`),
and the two plans wait for each other at the hand-over (:attr:`Phase.ready`):

* arm 0 lifts the lid by its handle, carries it level off the start bin, sets it down on the
  free half of its table, grasps the hammer's handle on the half nearer to itself
  (:data:`HANDOVER_GRIPS`), lifts it just over the bin's walls (its centre moved away from the
  head, which lies within ~1 cm of a wall), carries it out over the table's edge while it rises,
  offers it above the gap (handle along y, the free half towards arm 1, the gripper pointing
  down), holds it until arm 1 has closed on it, opens, rises and withdraws;
* arm 1 meanwhile grasps the cube, carries it over the trash bin and drops it there, waits above
  the offered handle's free half, descends onto it once arm 0 holds it out, closes, waits until
  arm 0 has let go and risen, carries the hammer (its middle) over the target bin's centre,
  lowers it to ~3 cm above the floor, opens and withdraws (with ``terminate_on_success`` the
  episode ends when the hammer first touches the floor: while it is lowered or just after the
  release).

Every grasp waits until the grip site is within tolerance of the grasp point and closes with the
fingers across the part (the lid's handle, the cube's faces, the hammer's handle). Per-episode
variation from the expert's seed: segment durations x U(0.85, 1.15), hover heights and the
hand-over point. Actions: each arm's world-frame OSC delta rotated into its base frame (the
opposed bases are turned by ±π/2 about z; robosuite's OSC takes deltas in the base frame).

Use: ``expert = TransportExpert(seed); expert.reset(env); action = expert.act(obs, env)``
(``(14,)``: arm 0's action, then arm 1's) on ``KP/Transport-v0``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from scipy.spatial.transform import Rotation

from kan_policy.envs.robomimic.expert import (
    APPROACH_TOLERANCE,
    GRASP_TOLERANCE,
    PLACE_TOLERANCE,
    _body_pose,
    _closing_heading,
    _eef_pose,
    _heading,
    _pointing_down,
    _ScriptedExpert,
    _up,
)
from kan_policy.envs.robomimic.waypoints import (
    CLOSE,
    OPEN,
    Phase,
    PoseTarget,
    WaypointTracker,
    nearest_symmetric_yaw,
    yaw_rotation,
)

#: m: arm 0's and arm 1's grasps on the hammer's handle, from the handle's centre along its axis
#: (the handle runs 0.1 m each way, the head's near face 0.1 m away: arm 0's grasp slips by up to
#: ~3 cm towards it while it carries, and its open fingers must clear it as they rise).
HANDOVER_GRIPS = (0.04, 0.06)
#: m: the hand-over point (the handle's centre), x and height ranges; y = 0, the gap's middle.
HANDOVER_X, HANDOVER_Z = (-0.03, 0.03), (1.02, 1.08)
LID_LIFT = 0.12  # m: the lid's lift off the start bin
LID_SET_DOWN_X = -0.2  # m: the lid's centre on arm 0's table, the half the start bin leaves free
CLEAR_Y = -0.3  # m: arm 0's grip over its table's inner edge, on the way to the hand-over
CARRY_Z = 1.06  # m: grip height that carries the cube and the hammer over the bins' walls
#: m: arm 0's grip height that lifts the hammer just over the start bin's walls: it moves out
#: from its base before it rises further (close to the base, high up, its elbow folds to the
#: joint's limit and the OSC stalls there)
WALL_CLEAR_Z = 1.0
HEAD_CLEARANCE = 0.02  # m: the lifted hammer's centre from the start bin's, away from its head
#: m: the hammer's middle from the handle's centre towards the head (handle end -0.1 m, head's
#: far face +0.132 m).
HAMMER_MIDDLE = 0.016
TRASH_PERIOD = np.pi / 2  # the cube's yaw symmetry


def _geom_pose(robosuite_env: Any, name: str) -> tuple[np.ndarray, Rotation]:
    sim = robosuite_env.sim
    geom = sim.model.geom_name2id(name)
    return np.array(sim.data.geom_xpos[geom]), Rotation.from_matrix(
        sim.data.geom_xmat[geom].reshape(3, 3)
    )


def _fixed(position: np.ndarray, rotation: Rotation) -> PoseTarget:
    """A target that does not depend on the state."""
    return lambda env: (position, rotation)


def _across(turn_from: float, closing: float, line_heading: float) -> float:
    """The yaw turn (rad) of a gripper closing along ``closing`` that closes across a line.

    Of the two turns (π apart), the one nearest ``turn_from``.
    """
    return nearest_symmetric_yaw(line_heading + np.pi / 2 - closing, turn_from, np.pi)


class TransportExpert(_ScriptedExpert):
    """Transport by two arms with a hand-over above the gap (module doc)."""

    VERSION = "1"

    def __init__(self, seed: int) -> None:
        super().__init__(seed)
        self._trackers: list[WaypointTracker] = []
        self._base_rotations: list[Rotation] = []

    def reset(self, env: gym.Env) -> None:
        """Plans both arms' episodes from the env's state just after reset."""
        robosuite_env = env.unwrapped.robosuite_env
        self._base_rotations = [
            Rotation.from_matrix(robot.part_controllers["right"].origin_ori)
            for robot in robosuite_env.robots
        ]
        self._trackers = [WaypointTracker(p) for p in self.plans(robosuite_env)]

    def act(self, obs: dict[str, np.ndarray], env: gym.Env) -> np.ndarray:
        """The action ``(14,)``: each arm's normalised OSC delta (its base frame) and gripper."""
        if not self._trackers:
            raise RuntimeError(f"{type(self).__name__}.act called before reset(env)")
        robosuite_env = env.unwrapped.robosuite_env
        actions = []
        for arm, (tracker, base) in enumerate(zip(self._trackers, self._base_rotations)):
            eef_rot = _eef_pose(robosuite_env, arm)[1]
            world = tracker.act(obs[f"robot{arm}_eef_pos"], eef_rot, robosuite_env)
            to_base = base.inv()
            delta = np.concatenate([to_base.apply(world[:3]), to_base.apply(world[3:6])])
            actions.append(np.append(np.clip(delta, -1.0, 1.0), world[6]))
        return np.concatenate(actions).astype(np.float32)

    def _reached(self, arm: int, name: str) -> Callable[[Any], bool]:
        """``ready`` condition: arm ``arm``'s plan has started its phase ``name``."""

        def ready(env: Any) -> bool:
            tracker = self._trackers[arm]
            names = [p.name for p in tracker.phases]
            return tracker.index >= names.index(name)

        return ready

    def plans(self, robosuite_env: Any) -> tuple[list[Phase], list[Phase]]:
        """Arm 0's and arm 1's phases (module doc)."""
        handover = np.array([self.rng.uniform(*HANDOVER_X), 0.0, self.rng.uniform(*HANDOVER_Z)])
        return self._arm0_plan(robosuite_env, handover), self._arm1_plan(robosuite_env, handover)

    # --- arm 0: lid, then the hammer up to the hand-over ------------------------------------
    def _arm0_plan(self, robosuite_env: Any, handover: np.ndarray) -> list[Phase]:
        transport = robosuite_env.transport
        handle_name = transport.lid.handle_geoms[0]
        start = _pointing_down(_eef_pose(robosuite_env, 0)[1])
        closing = _closing_heading(robosuite_env, 0)
        handle_pos, handle_rot = _geom_pose(robosuite_env, handle_name)
        # the handle is a box long along its y axis: close across it
        lid_turn = _across(0.0, closing, _heading(handle_rot) + np.pi / 2)
        lid_rot = yaw_rotation(lid_turn) * start
        # the handle's centre once the lid lies on the table (`table_offsets`: the tops' centres)
        table_z = float(robosuite_env.table_offsets[0][2])
        set_down = np.array(
            [LID_SET_DOWN_X, handle_pos[1], table_z + _lid_handle_height(robosuite_env)]
        )
        lid_hover = self.rng.uniform(0.06, 0.10)
        lifted_lid = handle_pos + _up(LID_LIFT)
        over_set_down = np.array([set_down[0], set_down[1], lifted_lid[2]])

        def at_handle(env: Any) -> tuple[np.ndarray, Rotation]:
            return _geom_pose(env, handle_name)[0], lid_rot

        def above_handle(env: Any) -> tuple[np.ndarray, Rotation]:
            return at_handle(env)[0] + _up(lid_hover), lid_rot

        axis = _hammer_axis(robosuite_env)
        # arm 0 holds the half of the handle nearer to itself (towards -y)
        grip = -HANDOVER_GRIPS[0] * np.sign(axis[1])
        hammer_turn = _across(lid_turn, closing, np.arctan2(axis[1], axis[0]))
        hammer_rot = yaw_rotation(hammer_turn) * start
        hammer_hover = self.rng.uniform(0.16, 0.20)

        def at_hammer(env: Any) -> tuple[np.ndarray, Rotation]:
            return _handle_point(env, grip) + _up(0.005), hammer_rot

        def above_hammer(env: Any) -> tuple[np.ndarray, Rotation]:
            return at_hammer(env)[0] + _up(hammer_hover), hammer_rot

        start_bin = _body_pose(
            robosuite_env, robosuite_env.sim.model.body_name2id(transport.start_bin.root_body)
        )[0]
        # the hammer's centre rises from the bin's centre moved away from the head: the head's
        # far face lies within ~1 cm of the wall
        head = axis[:2] / np.linalg.norm(axis[:2])
        lift_centre = start_bin[:2] - HEAD_CLEARANCE * head

        def lifted(env: Any) -> tuple[np.ndarray, Rotation]:
            eef_pos = _eef_pose(env, 0)[0]
            shift = lift_centre - _body_pose(env, transport.payload_body_id)[0][:2]
            return np.array([*(eef_pos[:2] + shift), WALL_CLEAR_Z]), hammer_rot

        def cleared(env: Any) -> tuple[np.ndarray, Rotation]:
            eef_pos = _eef_pose(env, 0)[0]
            return np.array([eef_pos[0], CLEAR_Y, CARRY_Z]), hammer_rot

        def offered(env: Any) -> tuple[np.ndarray, Rotation]:
            # the grip that puts the held point at the hand-over, the handle along y
            return _holding_pose(env, 0, grip, handover + np.array([0.0, -HANDOVER_GRIPS[0], 0.0]))

        def raised(env: Any) -> tuple[np.ndarray, Rotation]:
            eef_pos, eef_rot = _eef_pose(env, 0)
            return eef_pos + _up(0.08), eef_rot

        def withdrawn(env: Any) -> tuple[np.ndarray, Rotation]:
            eef_pos, eef_rot = _eef_pose(env, 0)
            return np.array([eef_pos[0], CLEAR_Y, eef_pos[2]]), eef_rot

        d = self._duration
        return [
            Phase("approach", above_handle, d(1.2), OPEN, APPROACH_TOLERANCE),
            Phase("descend", at_handle, d(0.8), OPEN, GRASP_TOLERANCE),
            Phase("grasp", at_handle, d(0.5), CLOSE, freeze=True),
            Phase("lift_lid", _fixed(lifted_lid, lid_rot), d(0.8), CLOSE),
            # level until the lid has cleared the start bin's walls
            Phase("carry_lid", _fixed(over_set_down, lid_rot), d(1.2), CLOSE),
            Phase("lower_lid", _fixed(set_down + _up(0.02), lid_rot), d(0.8), CLOSE),
            Phase("release_lid", _fixed(set_down + _up(0.02), lid_rot), d(0.3), OPEN),
            Phase("rise_lid", _fixed(set_down + _up(0.2), lid_rot), d(0.6), OPEN),
            Phase("approach_hammer", above_hammer, d(1.2), OPEN, APPROACH_TOLERANCE),
            Phase("descend_hammer", at_hammer, d(1.0), OPEN, GRASP_TOLERANCE),
            Phase("grasp_hammer", at_hammer, d(0.5), CLOSE, freeze=True),
            Phase("lift_hammer", lifted, d(0.8), CLOSE),
            # out over the table's edge first: the elbow, folded over the start bin, unfolds
            Phase("clear", cleared, d(0.8), CLOSE, freeze=True),
            Phase("offer", offered, d(1.2), CLOSE, APPROACH_TOLERANCE),
            Phase("hold_out", offered, 0.2, CLOSE, ready=self._reached(1, "wait_release")),
            Phase("let_go", offered, d(0.4), OPEN, freeze=True),
            Phase("rise_off", raised, d(0.5), OPEN, freeze=True),
            Phase("withdraw", withdrawn, d(0.8), OPEN, freeze=True),
        ]

    # --- arm 1: the trash, then the hammer from the hand-over into the target bin -----------
    def _arm1_plan(self, robosuite_env: Any, handover: np.ndarray) -> list[Phase]:
        transport = robosuite_env.transport
        start = _pointing_down(_eef_pose(robosuite_env, 1)[1])
        closing = _closing_heading(robosuite_env, 1)
        cube = transport.trash_body_id
        cube_rot = _body_pose(robosuite_env, cube)[1]
        cube_turn = nearest_symmetric_yaw(_heading(cube_rot) - closing, 0.0, TRASH_PERIOD)
        cube_rot_grip = yaw_rotation(cube_turn) * start
        trash_bin = transport.trash_bin_pos  # the floor's centre
        target_bin = transport.target_bin_pos
        floor_top = trash_bin[2] + _floor_half_thickness(robosuite_env)
        cube_hover = self.rng.uniform(0.17, 0.20)

        def at_cube(env: Any) -> tuple[np.ndarray, Rotation]:
            return _body_pose(env, cube)[0] + _up(-0.005), cube_rot_grip

        def above_cube(env: Any) -> tuple[np.ndarray, Rotation]:
            return at_cube(env)[0] + _up(cube_hover), cube_rot_grip

        def cube_lifted(env: Any) -> tuple[np.ndarray, Rotation]:
            eef_pos, eef_rot = _eef_pose(env, 1)
            return np.array([eef_pos[0], eef_pos[1], CARRY_Z]), eef_rot

        over_trash_bin = np.array([trash_bin[0], trash_bin[1], CARRY_Z])
        drop = np.array([trash_bin[0], trash_bin[1], floor_top + 0.06])

        # the hand-over: across the handle (along y once offered), on its free half
        take_turn = _across(cube_turn, closing, np.pi / 2)
        take_rot = yaw_rotation(take_turn) * start
        grip = HANDOVER_GRIPS[1] * np.sign(_hammer_axis(robosuite_env)[1])
        take_hover = self.rng.uniform(0.06, 0.10)
        above_take = handover + np.array([0.0, HANDOVER_GRIPS[1], take_hover])

        def at_take(env: Any) -> tuple[np.ndarray, Rotation]:
            axis = _hammer_axis(env)
            turn = _across(take_turn, closing, np.arctan2(axis[1], axis[0]))
            return _handle_point(env, grip), yaw_rotation(turn) * start

        def over_target(height: float) -> PoseTarget:
            def target(env: Any) -> tuple[np.ndarray, Rotation]:
                # the hammer's middle (handle end to head) over the bin's centre
                middle = np.array([target_bin[0], target_bin[1], height])
                return _holding_pose(env, 1, grip, middle, middle=True)

            return target

        hammer_drop = floor_top + 0.05
        d = self._duration
        return [
            Phase("approach", above_cube, d(1.4), OPEN, APPROACH_TOLERANCE),
            Phase("descend", at_cube, d(1.0), OPEN, GRASP_TOLERANCE),
            Phase("grasp", at_cube, d(0.5), CLOSE, freeze=True),
            Phase("lift_trash", cube_lifted, d(0.8), CLOSE, freeze=True),
            Phase(
                "carry_trash", _fixed(over_trash_bin, cube_rot_grip), d(1.4), CLOSE, PLACE_TOLERANCE
            ),
            Phase("lower_trash", _fixed(drop, cube_rot_grip), d(0.6), CLOSE),
            Phase("release_trash", _fixed(drop, cube_rot_grip), d(0.3), OPEN),
            Phase("rise_trash", _fixed(over_trash_bin, cube_rot_grip), d(0.6), OPEN),
            Phase(
                "await_hammer",
                _fixed(above_take, take_rot),
                d(1.4),
                OPEN,
                APPROACH_TOLERANCE,
                ready=self._reached(0, "hold_out"),
            ),
            Phase("descend_take", at_take, d(0.8), OPEN, GRASP_TOLERANCE),
            Phase("take", at_take, d(0.5), CLOSE, freeze=True),
            Phase(
                "wait_release", at_take, 0.1, CLOSE, freeze=True, ready=self._reached(0, "withdraw")
            ),
            Phase("carry_hammer", over_target(CARRY_Z), d(1.4), CLOSE, PLACE_TOLERANCE),
            Phase("lower_hammer", over_target(hammer_drop), d(0.8), CLOSE),
            Phase("release_hammer", over_target(hammer_drop), d(0.3), OPEN, freeze=True),
            Phase(
                "withdraw",
                _fixed(np.array([target_bin[0], target_bin[1], CARRY_Z]), take_rot),
                d(0.8),
                OPEN,
            ),
        ]


def _hammer_axis(robosuite_env: Any) -> np.ndarray:
    """Unit vector (3,) along the hammer's handle, from its centre towards the head (body z)."""
    return _body_pose(robosuite_env, robosuite_env.transport.payload_body_id)[1].apply([0, 0, 1.0])


def _handle_point(robosuite_env: Any, offset: float) -> np.ndarray:
    """The point (3,) m on the handle's axis ``offset`` m from its centre towards the head."""
    position, rotation = _body_pose(robosuite_env, robosuite_env.transport.payload_body_id)
    return position + rotation.apply([0.0, 0.0, offset])


def _holding_pose(
    robosuite_env: Any, arm: int, grip: float, goal: np.ndarray, *, middle: bool = False
) -> tuple[np.ndarray, Rotation]:
    """The grip pose of arm ``arm`` that puts the hammer at ``goal``, its handle along y.

    ``goal`` is where the held point (``grip`` m along the handle) goes, or with ``middle`` the
    hammer's middle; the hammer turns about z only, keeping the sign of its axis' y.
    """
    eef_pos, eef_rot = _eef_pose(robosuite_env, arm)
    axis = _hammer_axis(robosuite_env)
    turn = yaw_rotation(np.arctan2(np.sign(axis[1]), 0.0) - np.arctan2(axis[1], axis[0]))
    held = _handle_point(robosuite_env, grip)
    goal_held = goal
    if middle:
        goal_held = goal + (grip - HAMMER_MIDDLE) * np.array([0.0, np.sign(axis[1]), 0.0])
    # the grip pointing straight down: an arm at full stretch tilts it otherwise
    return goal_held + turn.apply(eef_pos - held), turn * _pointing_down(eef_rot)


def _lid_handle_height(robosuite_env: Any) -> float:
    """Height (m) of the lid handle's centre above the lid's underside."""
    transport = robosuite_env.transport
    sim = robosuite_env.sim
    lid = sim.model.body_name2id(transport.lid.root_body)
    geoms = np.flatnonzero(sim.model.geom_bodyid == lid)
    bottom = min(sim.data.geom_xpos[g][2] - sim.model.geom_size[g][2] for g in geoms)
    return float(_geom_pose(robosuite_env, transport.lid.handle_geoms[0])[0][2] - bottom)


def _floor_half_thickness(robosuite_env: Any) -> float:
    """Half the thickness (m) of a bin's floor."""
    sim = robosuite_env.sim
    return float(
        sim.model.geom_size[
            sim.model.geom_name2id(robosuite_env.transport.trash_bin.base_geoms[0])
        ][2]
    )
