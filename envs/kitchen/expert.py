"""A scripted Franka Kitchen expert: per-subtask grasp/push plans on privileged state, chained."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence

import gymnasium as gym
import mujoco
import numpy as np

from kan_policy.envs.kitchen.arm_control import (
    ARM_DOF,
    FORWARD,
    ArmIK,
    PosePath,
    Segment,
    arc,
    line,
    minimum_jerk,
    rotation_about,
    via_curve,
)
from kan_policy.envs.kitchen.env import (
    BONUS_THRESH,
    OBS_ELEMENT_GOALS,
    subtask_distance,
)
from kan_policy.envs.kitchen.task import (
    CONTROL_DT,
    EXPERT_SUBTASKS,
    ROBOT_QPOS_DIM,
    TERMINATE_AFTER,
    check_subtasks,
)

OPEN, CLOSED = 0.04, 0.0  # m per finger
# The handle sits this far in front of the end_effector site when grasped (pads 4.5 cm long).
GRASP_DEPTH = 0.012  # m
#: Knob twist: the fingers close on the knob's fin this far out along it from the knob axis
#: (the fin reaches 4.8 cm), their tips this far short of the knob's base disc (m).
KNOB_GRASP_HEIGHT, KNOB_CLEARANCE = 0.025, 0.004
#: Planned peak joint speed as a fraction of each arm joint's damping-limited speed (the
#: servo's force limit / the joint damping: 0.87 rad/s for joints 1-4, 1.2 rad/s for 5-7).
SPEED_FRACTION = 1.0
#: The same for free-space travel in joint space: planned faster than the servos can follow
#: (they lag at their force limit, a settle segment waits for them), so it takes about as
#: long as the arm needs.
TRAVEL_SPEED_FRACTION = 2.0
APPROACH_SPEED_FRACTION = 1.3  # the straight moves in and out, clear of contact
SOLVED = 0.002  # IK pose error (m, weighted rad) below which a solution counts as exact
#: The episode's speed factor (it scales all durations but the knob's) is drawn from this range.
SPEED_RANGE = (1.0, 1.3)
KNOB_SPEED = 1.5  # rad/s: peak knob speed of the twist (the knob's damping resists it)
#: Most extra steps holding a segment's end for the arm to catch up: after a travel, after a
#: move in and after a manipulation; and the end-effector lag (m) that counts as caught up.
SETTLE_STEPS, APPROACH_SETTLE, ACTION_SETTLE, SETTLE_DISTANCE = 15, 1, 8, 0.025
CLOSE_STEPS, RELEASE_STEPS = 3, 2  # the fingers closing on a handle, opening to let go
SLIDE_PULL = 0.18  # m: the slide cabinet's pull (it passes at 0.07 m, let go at 0.12 m)
INTEGRAL_GAIN, MAX_BIAS = 0.3, 0.15  # per step, rad
INTEGRAL_ZONE = 0.15  # rad: joints further off their target do not integrate
#: The microwave handle is grasped with the approach axis pitched this far (rad) below
#: horizontal: a level gripper reaches the low handle only with joint 2 at its limit.
MICROWAVE_PITCH = -0.6
#: Random orders start with this subtask when they include it (see the class docstring).
FIRST_SUBTASK = "microwave"
#: Travels to and from this subtask pass through a pose halfway between their ends, pulled
#: back from the wall to at most this world y (m).
VIA_SUBTASK, VIA_Y = "microwave", 0.30
PRE_DISTANCE = 0.07  # m: the pre-contact pose lies this far back along the approach axis
BACK_OFF = 0.06  # m: the retreat along the approach axis before a travel (clear of the wall)
COMPLETION_MARGIN = 0.05  # qpos units inside BONUS_THRESH before letting go
KNOB_MARGIN = 0.2  # the twist ends once the knob is this close to its goal (0.1 of 0.3)
#: Extra IK start configurations (rad) besides the current one: left low, left high, right.
SEEDS = (
    np.array([-1.3, -1.7, 1.9, -1.3, -1.0, 1.1, 2.7]),
    np.array([-1.5, -0.7, 1.7, -1.2, 0.1, 1.3, 0.6]),
    np.array([0.7, -0.4, -0.5, -2.0, -0.2, 1.6, 0.0]),
)


class KitchenExpert:
    """Scripted kitchen expert: 5 subtasks (`EXPERT_SUBTASKS`), the microwave first.

    A default episode does `TERMINATE_AFTER` (5) of `EXPERT_SUBTASKS` (bottom burner, top
    burner, light switch, slide cabinet, microwave): the microwave, then the other four in a
    random order (24 orders). The microwave leads because it is reliable only from the start
    pose: reached from a knob or the slide cabinet at the wall, the arm arrives at its low
    handle lagging or bumps the door and the grasp misses (measured: see README).

    Each subtask is a short plan of timed segments (`arm_control.Segment`) built from the live
    simulator state when the subtask starts: back off 6 cm along the gripper's approach axis,
    travel in joint space to a pre-contact pose 7 cm in front of the target (the IK solution
    chosen among several start configurations and both 180-degree rolls of the gripper: among
    those that also reach the end of the motion that follows, the one the travel reaches
    soonest), hold until the end effector lags its target by less than 2.5 cm, move in, then
    act: grasp the slide cabinet's handle and pull it along the slide; push the light switch's
    lever sideways with the closed fingertips; close the fingers across a burner knob's fin
    (its collision box, read from the simulator; the tips planned 4 mm short of the knob's
    base disc) and turn the gripper rigidly with the knob about the knob's joint axis to the
    goal angle; grasp the microwave's handle (``microhandle_site``) with the approach axis
    pitched 0.6 rad below horizontal and swing it about the door's hinge towards the goal
    angle. A travel to or from the microwave passes halfway through a pose pulled back from
    the wall (world y at most 0.3 m; a quadratic Bézier in joint space), clear of the door,
    its handle and the light switch. Each motion ends early once its subtask is complete
    (0.05 inside ``BONUS_THRESH``; a knob 0.2 inside), or holds its end until the arm has
    caught up; then the fingers open. Every segment is timed with a minimum-jerk profile
    (bell-shaped speed, zero at both ends) whose peak joint speed is set from each joint's
    damping-limited speed (servo force limit / joint damping, from the model): contact
    motions at that speed, the moves in and out at 1.3 times it, free-space travel planned at
    twice it (the servos lag at their force limit and the hold waits for them), the knob turn
    at most 1.5 rad/s; the episode's speed factor (1.0-1.3x) scales all durations but the
    knob limit. Each step the pose on the path becomes arm joints by damped least squares
    (`ArmIK`, warm-started from the last solution), plus an integral term on the joint error
    (it cancels the servos' sag under gravity; paused during joint-space travel and for joints
    more than 0.15 rad off); the action is the joint velocity that makes the env's position
    target ``q_obs + 2 a dt`` equal to those joints. No plan yet for the hinge cabinet and the
    kettle (see README).

    It reads privileged state (``env.unwrapped.model/data``), so it needs a
    `~kan_policy.envs.kitchen.env.KitchenEnv` (either observation type).

    Args:
        seed: Seed of the random order and speed (None: fresh entropy).
        subtasks: The subtasks, in order (names of `EXPERT_SUBTASKS`); default: ``n_subtasks``
            of `EXPERT_SUBTASKS` in a random order (the microwave first if drawn).
        n_subtasks: How many subtasks a random order has.

    Raises:
        ValueError: An unknown subtask, or one the expert has no plan for.
    """

    VERSION = "3"

    def __init__(
        self,
        seed: int | None = None,
        *,
        subtasks: Sequence[str] | None = None,
        n_subtasks: int = TERMINATE_AFTER,
    ) -> None:
        self.rng = np.random.default_rng(seed)
        if subtasks is not None:
            self.order = check_subtasks(subtasks, "KitchenExpert subtasks")
            unsupported = [s for s in self.order if s not in EXPERT_SUBTASKS]
            if unsupported:
                raise ValueError(
                    f"KitchenExpert has no plan for {unsupported}; it does {list(EXPERT_SUBTASKS)}"
                )
        else:
            if not 1 <= n_subtasks <= len(EXPERT_SUBTASKS):
                raise ValueError(
                    f"n_subtasks must be in 1..{len(EXPERT_SUBTASKS)}, got {n_subtasks!r}"
                )
            drawn = self.rng.permutation(EXPERT_SUBTASKS)[:n_subtasks].tolist()
            self.order = tuple(sorted(drawn, key=lambda name: name != FIRST_SUBTASK))
        self.speed = float(self.rng.uniform(SPEED_RANGE[0], SPEED_RANGE[1]))

    # --- episode ----------------------------------------------------------------------------
    def reset(self, env: gym.Env) -> None:
        """Starts the episode: the first subtask's plan from the env's state."""
        sim = env.unwrapped
        self.model, self.data = sim.model, sim.data
        self.ik = ArmIK(self.model, self.data.qpos[:ARM_DOF].copy(), posture_gain=0.0)
        self.eef = self.ik.site
        # Peak joint speeds of the plans (rad/s): each arm servo's force limit over its joint's
        # damping, the speed where the servo can no longer drive the joint.
        actuators = [
            int(np.flatnonzero(self.model.actuator_trnid[:, 0] == j)[0]) for j in range(ARM_DOF)
        ]
        force = np.abs(self.model.actuator_forcerange[actuators]).min(axis=1)
        damping = self.model.dof_damping[self.model.jnt_dofadr[:ARM_DOF]]
        self.max_speed = force / damping
        self.arm = self.data.qpos[:ARM_DOF].copy()
        self.bias = np.zeros(ARM_DOF)
        self.pending = deque(self.order)
        self.previous: str | None = None
        self.via_travel = False
        self.segments: deque[Segment] = deque()
        self.current: Segment | None = None
        self.t = 0
        self.grip = OPEN

    def act(self, obs: np.ndarray | dict, env: gym.Env) -> np.ndarray:
        """The ``(9,)`` joint-velocity action of this step."""
        segment = self._segment()
        grip = self.grip
        if segment is not None:
            self.t += 1
            s = minimum_jerk(self.t / segment.steps)  # 1 while a segment's end is held
            grip = segment.grip
            if segment.via is not None:
                self.arm = via_curve(self.start_arm, segment.via, segment.joints, s)
            elif segment.joints is not None:
                self.arm = self.start_arm + s * (segment.joints - self.start_arm)
            else:
                position, rotation = segment.path(s)
                seed = self.data.qpos.copy()
                seed[:ARM_DOF] = self.arm  # warm start: last step's solution
                self.arm, _ = self.ik.solve(seed, position, rotation, iterations=20)
        # Integral action on the joint error: cancels the servos' sag under gravity and load. It
        # pauses while a joint-space travel moves (the servos lag behind it at their force
        # limit; integrating that lag would overshoot) and for joints far off their target.
        error = self.arm - self.data.qpos[:ARM_DOF]
        travelling = segment is not None and segment.joints is not None and self.t < segment.steps
        near = (np.abs(error) < INTEGRAL_ZONE) & (not travelling)
        self.bias = np.clip(self.bias + INTEGRAL_GAIN * error * near, -MAX_BIAS, MAX_BIAS)
        target = np.concatenate([self.arm + self.bias, [grip, grip]])
        observed = obs["observation"] if isinstance(obs, dict) else obs
        velocity = (target - np.asarray(observed[:ROBOT_QPOS_DIM])) / (2.0 * CONTROL_DT)
        return np.clip(velocity, -1.0, 1.0).astype(np.float32)

    def _segment(self) -> Segment | None:
        current = self.current
        if current is not None:
            if current.done is not None and current.done():
                finished = True
            elif self.t < current.steps:
                finished = False
            else:
                qpos = self.data.qpos.copy()
                qpos[:ARM_DOF] = self.arm
                lag = self.ik.pose(qpos)[0] - self.data.site_xpos[self.eef]
                caught_up = float(np.linalg.norm(lag)) < SETTLE_DISTANCE
                finished = caught_up or self.t >= current.steps + current.settle
            if not finished:
                return current
            self.grip = current.grip
        while not self.segments and self.pending:
            self.segments.extend(self._plan(self.pending.popleft()))
        if not self.segments:
            self.current = None
            return None
        self.current, self.t = self.segments.popleft(), 0
        self.start_arm = self.arm.copy()
        if self.current.path is None and self.current.joints is None:
            self.current.joints = self.arm.copy()  # hold
        return self.current

    # --- geometry ---------------------------------------------------------------------------
    def _id(self, kind: mujoco.mjtObj, name: str) -> int:
        return mujoco.mj_name2id(self.model, kind, name)

    def _site(self, name: str) -> np.ndarray:
        return self.data.site_xpos[self._id(mujoco.mjtObj.mjOBJ_SITE, name)].copy()

    def _joint(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        joint = self._id(mujoco.mjtObj.mjOBJ_JOINT, name)
        return self.data.xanchor[joint].copy(), self.data.xaxis[joint].copy()

    def _collision_geoms(self, body: int, geom_type: mujoco.mjtGeom) -> list[int]:
        model = self.model
        return [
            g
            for g in range(model.ngeom)
            if model.geom_bodyid[g] == body
            and model.geom_type[g] == geom_type
            and (model.geom_contype[g] or model.geom_conaffinity[g])
        ]

    def _tip_reach(self) -> float:
        """How far the closed fingertips reach past the end_effector site (m).

        Measured along the site's approach axis on the finger bodies' collision capsules.
        """
        qpos = np.concatenate([self.arm, self.data.qpos[ARM_DOF:]])
        qpos[ARM_DOF : ARM_DOF + 2] = CLOSED
        here, rotation = self.ik.pose(qpos)
        data, reach = self.ik.data, 0.0
        for joint in range(ARM_DOF, ARM_DOF + 2):  # the finger joints
            body = self.model.jnt_bodyid[joint]
            for g in self._collision_geoms(body, mujoco.mjtGeom.mjGEOM_CAPSULE):
                radius, half = self.model.geom_size[g, :2]
                ends = data.geom_xpos[g] + np.outer((-half, half), data.geom_xmat[g][2::3])
                reach = max(reach, float(((ends - here) @ rotation[:, 2]).max()) + radius)
        return reach

    def _joint_steps(self, change: np.ndarray, minimum: int = 4, fraction: float = 1.0) -> int:
        """Steps of a minimum-jerk move by ``change`` (7,) rad.

        Its peak joint speed (1.875 x the mean) stays at ``fraction`` x `max_speed`; the
        episode's speed factor scales the duration.
        """
        seconds = 1.875 * float(np.max(np.abs(change) / self.max_speed)) / fraction
        return max(minimum, int(np.ceil(seconds / (CONTROL_DT * self.speed))))

    def _path_steps(
        self, path: PosePath, arm: np.ndarray, minimum: int = 4, fraction: float = SPEED_FRACTION
    ) -> int:
        """`_joint_steps` of the joint motion that follows ``path`` from ``arm`` (7,)."""
        seed = self.data.qpos.copy()
        seed[:ARM_DOF] = arm
        change = np.zeros(ARM_DOF)
        for s in np.linspace(0.0, 1.0, 6)[1:]:
            solution, _ = self.ik.solve(seed, *path(float(s)), iterations=50)
            change += np.abs(solution - seed[:ARM_DOF])
            seed[:ARM_DOF] = solution
        return self._joint_steps(change, minimum, fraction)

    def _follow_error(self, path: PosePath, arm: np.ndarray, points: int = 8) -> float:
        """Largest pose error along ``path`` tracked from ``arm`` (7,) as the controller does.

        Each point is solved warm-started from the last one with few iterations, so a joint
        that runs into its limit leaves an error instead of a jump to another IK branch.
        """
        seed = self.data.qpos.copy()
        seed[:ARM_DOF] = arm
        seed[:ARM_DOF], worst = self.ik.solve(seed, *path(0.0), iterations=150)
        for s in np.linspace(0.0, 1.0, points + 1)[1:]:
            seed[:ARM_DOF], error = self.ik.solve(seed, *path(float(s)), iterations=40)
            worst = max(worst, error)
        return worst

    def _done(self, subtask: str, margin: float = COMPLETION_MARGIN):
        return lambda: bool(subtask_distance(self.data.qpos, subtask) < BONUS_THRESH - margin)

    # --- plans ------------------------------------------------------------------------------
    def _reach(
        self,
        position: Callable[[np.ndarray], np.ndarray],
        rotations: Sequence[np.ndarray],
        motion: Callable[[np.ndarray], PosePath] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Arm joints (7,) and rotation reaching ``position(rotation)`` in one of ``rotations``.

        Solved from the current configuration and from `SEEDS`. The error is the IK error
        there plus, with ``motion``, `_follow_error` of the motion from that solution's
        neighbourhood (so a wrist that would run into its limit is not picked for a twist;
        the pre-contact pose and the motion's start lie close). Among the exact
        solutions (error below `SOLVED`) the one the joint-space travel reaches soonest wins;
        without any, the one of lowest error.
        """
        best = None
        for rotation in rotations:
            target = position(rotation)
            path = motion(rotation) if motion is not None else None
            for seed_arm in (self.arm, *SEEDS):
                seed = self.data.qpos.copy()
                seed[:ARM_DOF] = seed_arm
                arm, error = self.ik.solve(seed, target, rotation, iterations=150)
                if path is not None:
                    error += self._follow_error(path, arm)
                travel = float(np.max(np.abs(arm - self.arm) / self.max_speed))
                score = (round(error, 3) if error >= SOLVED else 0.0, travel)
                if best is None or score < best[0]:
                    best = (score, arm, rotation)
        return best[1], best[2]

    def _travel(self, arm: np.ndarray, grip: float) -> list[Segment]:
        """Back off `BACK_OFF` along the gripper's approach axis, then travel to ``arm``.

        The travel is in joint space (through a via pose pulled back to `VIA_Y` when it goes to
        or from `VIA_SUBTASK`); its end is held until the servos have caught up.
        """
        qpos = self.data.qpos.copy()
        qpos[:ARM_DOF] = self.arm
        here, r_here = self.ik.pose(qpos)
        back = here - BACK_OFF * r_here[:, 2]
        retreat = line(here, back, r_here, r_here)
        via, change = None, np.abs(arm - self.arm)
        if self.via_travel:
            qpos[:ARM_DOF] = arm
            there, r_there = self.ik.pose(qpos)
            point = 0.5 * (back + there)
            point[1] = min(point[1], VIA_Y)
            qpos[:ARM_DOF] = 0.5 * (self.arm + arm)
            via, _ = self.ik.solve(qpos, point, r_there, iterations=100)
            change = np.abs(via - self.arm) + np.abs(arm - via)
        return [
            Segment(
                retreat, self._path_steps(retreat, self.arm, 3, APPROACH_SPEED_FRACTION), self.grip
            ),
            # Joint speeds are planned from the back-off's end (about the current joints).
            Segment(
                None,
                self._joint_steps(change, 8, TRAVEL_SPEED_FRACTION),
                grip,
                joints=arm,
                via=via,
            ),
            Segment(None, 1, grip, joints=arm, settle=SETTLE_STEPS),  # let the servos catch up
        ]

    def _approach(self, pre: np.ndarray, start: np.ndarray, arm: np.ndarray, rotation, grip):
        """The straight move in from ``pre`` (reached with joints ``arm``) to ``start``."""
        move_in = line(pre, start, rotation, rotation)
        steps = self._path_steps(move_in, arm, 5, APPROACH_SPEED_FRACTION)
        return Segment(move_in, steps, grip, settle=APPROACH_SETTLE)

    def _grasp_handle(
        self,
        handle: np.ndarray,
        rotation: np.ndarray,
        motion: Callable[[np.ndarray, np.ndarray], PosePath],
        depth: float = GRASP_DEPTH,
    ) -> tuple[list[Segment], PosePath, np.ndarray]:
        """Travel, move in along the approach axis and close on a handle at ``handle``.

        ``rotation`` and its 180-degree roll about the approach axis grip alike; the one whose
        ``motion(grasp position, rotation)`` (the manipulation after the grasp) is reachable
        is used. Returns the segments, that motion's path and the arm joints at the grasp.
        """
        rolled = rotation @ rotation_about(np.array([0.0, 0.0, 1.0]), np.pi)

        def grasp_of(r: np.ndarray) -> np.ndarray:
            return handle - depth * r[:, 2]

        arm, rotation = self._reach(
            lambda r: grasp_of(r) - PRE_DISTANCE * r[:, 2],
            (rotation, rolled),
            lambda r: motion(grasp_of(r), r),
        )
        grasp = grasp_of(rotation)
        pre = grasp - PRE_DISTANCE * rotation[:, 2]
        seed = self.data.qpos.copy()
        seed[:ARM_DOF] = arm
        at_grasp, _ = self.ik.solve(seed, grasp, rotation, iterations=150)
        segments = [
            *self._travel(arm, OPEN),
            self._approach(pre, grasp, arm, rotation, OPEN),
            Segment(line(grasp, grasp, rotation, rotation), CLOSE_STEPS, CLOSED),
        ]
        return segments, motion(grasp, rotation), at_grasp

    def _plan(self, subtask: str) -> list[Segment]:
        if subtask_distance(self.data.qpos, subtask) < BONUS_THRESH:
            return []
        # The open microwave door and its low handle: travels to and from it go round in front.
        self.via_travel = VIA_SUBTASK in (subtask, self.previous)
        self.previous = subtask
        plan = getattr(self, "_plan_" + subtask.replace(" ", "_"))(subtask)
        return [*plan, Segment(None, RELEASE_STEPS, OPEN)]  # let go where the motion ended

    def _plan_slide_cabinet(self, subtask: str) -> list[Segment]:
        shift = SLIDE_PULL * self._joint("slide_cabinet")[1]
        segments, pull, arm = self._grasp_handle(
            self._site("slide_site"), FORWARD, lambda grasp, r: line(grasp, grasp + shift, r, r)
        )
        steps = self._path_steps(pull, arm)
        segments.append(Segment(pull, steps, CLOSED, self._done(subtask), settle=ACTION_SETTLE))
        return segments

    def _knob(self, subtask: str, joint: str) -> list[Segment]:
        """Grasp the knob's fin across its width and turn it about the knob axis to its goal.

        The fin (the knob's long collision box) and the base disc (its cylinder) are read from
        the simulator at the knob's current angle; the fingers close on the fin
        `KNOB_GRASP_HEIGHT` out along it, their tips `KNOB_CLEARANCE` short of the disc, and
        the gripper then turns rigidly with the fin about the knob's joint axis.
        """
        joint_id = self._id(mujoco.mjtObj.mjOBJ_JOINT, joint)
        body = self.model.jnt_bodyid[joint_id]
        pivot, axis = self._joint(joint)  # the axis points out of the wall, towards the arm
        fin = self._collision_geoms(body, mujoco.mjtGeom.mjGEOM_BOX)[0]
        disc = self._collision_geoms(body, mujoco.mjtGeom.mjGEOM_CYLINDER)[0]
        fin_frame = self.data.geom_xmat[fin].reshape(3, 3)
        along = fin_frame[:, int(np.argmax(self.model.geom_size[fin]))]  # the fin's length
        along = along if along[2] >= 0 else -along  # the half pointing up at angle 0
        disc_front = self.data.geom_xpos[disc] + self.model.geom_size[disc, 1] * axis
        # The site's depth along the axis that puts the fingertips just short of the disc.
        depth = np.dot(disc_front - pivot, axis) + KNOB_CLEARANCE + self._tip_reach()
        handle = pivot + depth * axis + KNOB_GRASP_HEIGHT * along
        # FORWARD (fingers apart along world x) turned with the knob: fingers across the fin.
        angle = float(self.data.qpos[self.model.jnt_qposadr[joint_id]])
        rotation = rotation_about(axis, angle) @ FORWARD
        turn = OBS_ELEMENT_GOALS[subtask][0] - angle
        on_axis = pivot + depth * axis

        def twist(grasp: np.ndarray, r: np.ndarray) -> PosePath:
            return arc(grasp, r, on_axis, axis, turn)

        segments, path, arm = self._grasp_handle(handle, rotation, twist, depth=0.0)
        knob_steps = int(np.ceil(1.875 * abs(turn) / (KNOB_SPEED * CONTROL_DT)))
        steps = max(self._path_steps(path, arm), knob_steps)
        done = self._done(subtask, KNOB_MARGIN)
        segments.append(Segment(path, steps, CLOSED, done, settle=ACTION_SETTLE))
        return segments

    def _plan_bottom_burner(self, subtask: str) -> list[Segment]:
        return self._knob(subtask, "knob_Joint_2")

    def _plan_top_burner(self, subtask: str) -> list[Segment]:
        return self._knob(subtask, "knob_Joint_4")

    def _plan_microwave(self, subtask: str) -> list[Segment]:
        """Grasp the door's handle from above-front and swing it about the door hinge."""
        joint_id = self._id(mujoco.mjtObj.mjOBJ_JOINT, "microwave")
        pivot, axis = self._joint("microwave")
        angle = float(self.data.qpos[self.model.jnt_qposadr[joint_id]])
        turn = OBS_ELEMENT_GOALS[subtask][0] - angle
        pitch = rotation_about(np.array([0.0, 1.0, 0.0]), MICROWAVE_PITCH)
        rotation = rotation_about(axis, angle) @ FORWARD @ pitch
        segments, path, arm = self._grasp_handle(
            self._site("microhandle_site"),
            rotation,
            lambda grasp, r: arc(grasp, r, pivot, axis, turn),
        )
        steps = self._path_steps(path, arm)
        segments.append(Segment(path, steps, CLOSED, self._done(subtask), settle=ACTION_SETTLE))
        return segments

    def _plan_light_switch(self, subtask: str) -> list[Segment]:
        """Push the lever (at ``light_site``) 16 cm to the left with the closed fingertips."""
        lever = self._site("light_site")
        start = lever + np.array([0.06, -0.045, 0.0])
        pre = start - np.array([0.0, PRE_DISTANCE, 0.0])
        end = start - np.array([0.16, 0.0, 0.0])
        rolled = FORWARD @ rotation_about(np.array([0.0, 0.0, 1.0]), np.pi)
        arm, rotation = self._reach(lambda r: pre, (FORWARD, rolled))  # closed: symmetric
        push = line(start, end, rotation, rotation)
        seed = self.data.qpos.copy()
        seed[:ARM_DOF] = arm
        at_start, _ = self.ik.solve(seed, start, rotation, iterations=150)
        steps = self._path_steps(push, at_start)
        return [
            *self._travel(arm, CLOSED),
            self._approach(pre, start, arm, rotation, CLOSED),
            Segment(push, steps, CLOSED, self._done(subtask), settle=ACTION_SETTLE),
        ]
