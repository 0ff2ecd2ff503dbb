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
    line,
    minimum_jerk,
    rotation_about,
)
from kan_policy.envs.kitchen.env import BONUS_THRESH, subtask_distance
from kan_policy.envs.kitchen.task import (
    CONTROL_DT,
    EXPERT_SUBTASKS,
    ROBOT_QPOS_DIM,
    check_subtasks,
)

OPEN, CLOSED = 0.04, 0.0  # m per finger
# The handle sits this far in front of the end_effector site when grasped (pads 4.5 cm long).
GRASP_DEPTH = 0.012  # m
KNOB_DEPTH = 0.034  # m: the fingertips stop short of the knob's base disc
#: The knob push (m): the closed fingers' centre starts this far left of the knob axis (clear
#: of the 2.8 cm fin), this high above it, and moves this far to the right.
KNOB_PUSH_OFFSET, KNOB_PUSH_HEIGHT, KNOB_PUSH_LENGTH = 0.055, 0.03, 0.1
SETTLE_STEPS = 3
INTEGRAL_GAIN, MAX_BIAS = 0.3, 0.15  # per step, rad
COMPLETION_MARGIN = 0.05  # qpos units inside BONUS_THRESH before letting go
#: Extra IK start configurations (rad) besides the current one: left low, left high, right.
SEEDS = (
    np.array([-1.3, -1.7, 1.9, -1.3, -1.0, 1.1, 2.7]),
    np.array([-1.5, -0.7, 1.7, -1.2, 0.1, 1.3, 0.6]),
    np.array([0.7, -0.4, -0.5, -2.0, -0.2, 1.6, 0.0]),
)


class KitchenExpert:
    """Scripted kitchen expert: 4 subtasks (`EXPERT_SUBTASKS`) in a random order per episode.

    Each subtask is a short plan of timed segments (`arm_control.Segment`) built from the live
    simulator state when the subtask starts: back off 6 cm along the gripper's approach axis,
    travel in joint space to a pre-contact pose 8-10 cm in front of the target (the IK solution
    chosen among several start configurations and both 180-degree rolls of the gripper, scored
    on the reachability of the whole motion that follows), let the servos settle, move in, then
    act: grasp the slide cabinet's handle and pull it along the slide; push the light switch's
    lever sideways with the closed fingertips; push a burner knob's fin with the fingertips
    along its arc about the knob axis. Each motion ends early once its subtask is complete with
    a 0.05 margin inside ``BONUS_THRESH``, then the fingers open. Every segment is timed with a
    minimum-jerk profile (bell-shaped speed, zero at both ends); the episode's speed factor
    (0.85-1.2x) scales all durations. Each step the pose on the path becomes arm joints by
    damped least squares (`ArmIK`, warm-started from the last solution), plus an integral term
    on the joint error (it cancels the servos' sag under gravity); the action is the joint
    velocity that makes the env's position target ``q_obs + 2 a dt`` equal to those joints.
    No plan yet for the microwave, the hinge cabinet and the kettle (see README).

    It reads privileged state (``env.unwrapped.model/data``), so it needs a
    `~kan_policy.envs.kitchen.env.KitchenEnv` (either observation type).

    Args:
        seed: Seed of the random order and speed (None: fresh entropy).
        subtasks: The subtasks, in order (names of `EXPERT_SUBTASKS`); default: ``n_subtasks``
            of `EXPERT_SUBTASKS` in a random order.
        n_subtasks: How many subtasks a random order has.

    Raises:
        ValueError: An unknown subtask, or one the expert has no plan for.
    """

    VERSION = "1"

    def __init__(
        self,
        seed: int | None = None,
        *,
        subtasks: Sequence[str] | None = None,
        n_subtasks: int = len(EXPERT_SUBTASKS),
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
            self.order = tuple(self.rng.permutation(EXPERT_SUBTASKS)[:n_subtasks].tolist())
        self.speed = float(self.rng.uniform(0.85, 1.2))

    # --- episode ----------------------------------------------------------------------------
    def reset(self, env: gym.Env) -> None:
        """Starts the episode: the first subtask's plan from the env's state."""
        sim = env.unwrapped
        self.model, self.data = sim.model, sim.data
        self.ik = ArmIK(self.model, self.data.qpos[:ARM_DOF].copy(), posture_gain=0.0)
        self.arm = self.data.qpos[:ARM_DOF].copy()
        self.bias = np.zeros(ARM_DOF)
        self.pending = deque(self.order)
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
            s = minimum_jerk(self.t / segment.steps)
            grip = segment.grip
            if segment.joints is not None:
                self.arm = self.start_arm + s * (segment.joints - self.start_arm)
            else:
                position, rotation = segment.path(s)
                seed = self.data.qpos.copy()
                seed[:ARM_DOF] = self.arm  # warm start: last step's solution
                self.arm, _ = self.ik.solve(seed, position, rotation, iterations=20)
        # Integral action on the joint error: cancels the servos' sag under gravity and load.
        error = self.arm - self.data.qpos[:ARM_DOF]
        self.bias = np.clip(self.bias + INTEGRAL_GAIN * error, -MAX_BIAS, MAX_BIAS)
        target = np.concatenate([self.arm + self.bias, [grip, grip]])
        observed = obs["observation"] if isinstance(obs, dict) else obs
        velocity = (target - np.asarray(observed[:ROBOT_QPOS_DIM])) / (2.0 * CONTROL_DT)
        return np.clip(velocity, -1.0, 1.0).astype(np.float32)

    def _segment(self) -> Segment | None:
        current = self.current
        if current is not None:
            finished = self.t >= current.steps or (current.done is not None and current.done())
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
    def _site(self, name: str) -> np.ndarray:
        return self.data.site_xpos[
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, name)
        ].copy()

    def _joint(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        joint = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
        return self.data.xanchor[joint].copy(), self.data.xaxis[joint].copy()

    def _steps(self, distance: float, speed: float = 0.025, minimum: int = 4) -> int:
        """Steps for ``distance`` at a mean ``speed`` per step, scaled by the episode's speed."""
        return max(minimum, round(distance / (speed * self.speed)))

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

        Solved from the current configuration and from `SEEDS`. The score is the IK error
        there plus, with ``motion``, the error of the motion's end pose solved on from that
        solution (so a wrist near its limit is not picked for a twist); the lowest score wins,
        the solution nearest the current joints among equal ones.
        """
        best = None
        for rotation in rotations:
            target = position(rotation)
            end = motion(rotation)(1.0) if motion is not None else None
            for seed_arm in (self.arm, *SEEDS):
                seed = self.data.qpos.copy()
                seed[:ARM_DOF] = seed_arm
                arm, error = self.ik.solve(seed, target, rotation, iterations=150)
                if end is not None:
                    seed[:ARM_DOF] = arm
                    error += self.ik.solve(seed, *end, iterations=150)[1]
                score = (round(error, 3), float(np.abs(arm - self.arm).max()))
                if best is None or score < best[0]:
                    best = (score, arm, rotation)
        return best[1], best[2]

    def _travel(self, arm: np.ndarray, grip: float) -> list[Segment]:
        """Back off along the gripper's approach axis, then move to ``arm`` in joint space."""
        here, r_here = self.ik.pose(np.concatenate([self.arm, self.data.qpos[ARM_DOF:]]))
        back = here - 0.06 * r_here[:, 2]
        distance = float(np.abs(arm - self.arm).max()) + 0.3
        return [
            Segment(line(here, back, r_here, r_here), self._steps(0.06, 0.02), self.grip),
            Segment(None, self._steps(distance, 0.09, 8), grip, joints=arm),
            Segment(None, SETTLE_STEPS, grip, joints=arm),  # let the servos catch up
        ]

    def _grasp_handle(
        self,
        handle: np.ndarray,
        rotation: np.ndarray,
        motion: Callable[[np.ndarray, np.ndarray], PosePath],
        depth: float = GRASP_DEPTH,
    ) -> tuple[list[Segment], PosePath]:
        """Travel, move in along the approach axis and close on a handle at ``handle``.

        ``rotation`` and its 180-degree roll about the approach axis grip alike; the one whose
        ``motion(grasp position, rotation)`` (the manipulation after the grasp) is reachable
        is used. Returns the segments and that motion's path.
        """
        rolled = rotation @ rotation_about(np.array([0.0, 0.0, 1.0]), np.pi)

        def grasp_of(r: np.ndarray) -> np.ndarray:
            return handle - depth * r[:, 2]

        arm, rotation = self._reach(
            lambda r: grasp_of(r) - 0.10 * r[:, 2],
            (rotation, rolled),
            lambda r: motion(grasp_of(r), r),
        )
        grasp = grasp_of(rotation)
        pre = grasp - 0.10 * rotation[:, 2]
        segments = [
            *self._travel(arm, OPEN),
            Segment(line(pre, grasp, rotation, rotation), self._steps(0.10, 0.02), OPEN),
            Segment(line(grasp, grasp, rotation, rotation), 3, CLOSED),
        ]
        return segments, motion(grasp, rotation)

    def _plan(self, subtask: str) -> list[Segment]:
        if subtask_distance(self.data.qpos, subtask) < BONUS_THRESH:
            return []
        plan = getattr(self, "_plan_" + subtask.replace(" ", "_"))(subtask)
        return [*plan, Segment(None, 2, OPEN)]  # let go where the motion ended

    def _plan_slide_cabinet(self, subtask: str) -> list[Segment]:
        shift = 0.25 * self._joint("slide_cabinet")[1]
        segments, pull = self._grasp_handle(
            self._site("slide_site"), FORWARD, lambda grasp, r: line(grasp, grasp + shift, r, r)
        )
        segments.append(Segment(pull, self._steps(0.25), CLOSED, self._done(subtask)))
        return segments

    def _knob(self, subtask: str, site: str, joint: str) -> list[Segment]:
        """Push the upper half of the knob's upright fin sideways (+x) with the closed fingers.

        A push at height ``h`` above the axis turns the fin until the fingers reach its tip,
        ``acos(h / 4.8 cm)`` rad: 0.9 rad at ``h`` = 3 cm, past the 0.6 rad the subtask needs.
        """
        pivot, axis = self._joint(joint)
        knob = self._site(site)
        on_axis = pivot + np.dot(knob - pivot, axis) * axis
        start = on_axis + np.array([-KNOB_PUSH_OFFSET, 0.0, KNOB_PUSH_HEIGHT])
        start[1] = knob[1] - KNOB_DEPTH  # end_effector y that puts the fingertips on the fin
        end = start + np.array([KNOB_PUSH_LENGTH, 0.0, 0.0])
        pre = start - np.array([0.0, 0.08, 0.0])
        arm, rotation = self._reach(lambda r: pre, (FORWARD,))
        push = line(start, end, rotation, rotation)
        return [
            *self._travel(arm, CLOSED),
            Segment(line(pre, start, rotation, rotation), 9, CLOSED),
            Segment(push, self._steps(KNOB_PUSH_LENGTH, 0.008), CLOSED, self._done(subtask)),
        ]

    def _plan_bottom_burner(self, subtask: str) -> list[Segment]:
        return self._knob(subtask, "knob2_site", "knob_Joint_2")

    def _plan_top_burner(self, subtask: str) -> list[Segment]:
        return self._knob(subtask, "knob4_site", "knob_Joint_4")

    def _plan_light_switch(self, subtask: str) -> list[Segment]:
        lever = self._site("light_site")
        start = lever + np.array([0.06, -0.045, 0.0])
        pre = start - np.array([0.0, 0.08, 0.0])
        end = start - np.array([0.16, 0.0, 0.0])
        arm, rotation = self._reach(lambda r: pre, (FORWARD,))
        push = line(start, end, rotation, rotation)
        return [
            *self._travel(arm, CLOSED),
            Segment(line(pre, start, rotation, rotation), 5, CLOSED),
            Segment(push, self._steps(0.16, 0.02), CLOSED, self._done(subtask)),
        ]
