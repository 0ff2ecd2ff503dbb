"""Waypoint tracking for scripted arm experts: minimum-jerk segments, tolerance waits, OSC actions.

An expert is a list of :class:`Phase` s. Each phase moves a reference pose from where the
previous phase's reference ended to the phase's target pose along a minimum-jerk profile
(position, plus the phase's optional smooth path offset) and a slerp with the same profile
(orientation), then holds the target for the phase's hold time, until the end effector is
within the phase's tolerance (or a wait limit passes) and until the phase's optional ready
condition holds (e.g. another arm's progress). Targets are computed
from privileged simulator state each step (so a nudged object is followed) unless the phase
freezes its target when it starts. The action drives robosuite's OSC_POSE delta controller
towards the reference one step ahead; for an absolute-input OSC it is the goal pose that delta
action would set (see :meth:`WaypointTracker.act`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

#: OSC_POSE delta scaling of robosuite's BASIC controller: one unit of action (m, rad).
POSITION_SCALE, ROTATION_SCALE = 0.05, 0.5
CONTROL_DT = 0.05  # s
POSITION_GAIN = 1.5  # fraction of the remaining error commanded per step (the OSC lags)
ROTATION_GAIN = 1.0
MAX_WAIT = 2.0  # s: a tolerance wait gives up after this and the next phase starts
OPEN, CLOSE = -1.0, 1.0

#: ``target(env) -> (position (3,) m, orientation)``: a phase's goal end-effector pose.
PoseTarget = Callable[[Any], tuple[np.ndarray, Rotation]]


@dataclass(frozen=True)
class Phase:
    """One segment of a scripted motion.

    Attributes:
        name: What the phase does (for debugging and docs).
        target: The goal end-effector pose, from the env.
        duration: Length of the minimum-jerk segment (s).
        gripper: Gripper command during the phase (-1 opens, +1 closes).
        tolerance: End-effector distance to the target (m) to wait for before the next phase;
            None: go on when the segment ends.
        freeze: Compute the target once when the phase starts (e.g. lifting an object that
            moves with the gripper).
        hold: Time (s) the target is held after the segment before the tolerance wait (a
            pause).
        path_offset: ``offset(tau) -> (3,) m`` added to the reference position at normalised
            segment time ``tau`` (0 at the segment's start, 1 at its end, > 1 while holding or
            waiting); None: the straight minimum-jerk path.
        ready: ``ready(env) -> bool``: after the hold and the tolerance wait the target is held,
            with no time limit, until it is true; None: no condition.
    """

    name: str
    target: PoseTarget
    duration: float
    gripper: float
    tolerance: float | None = None
    freeze: bool = False
    hold: float = 0.0
    path_offset: Callable[[float], np.ndarray] | None = None
    ready: Callable[[Any], bool] | None = None


def minimum_jerk(tau: float) -> float:
    """Minimum-jerk progress ``10 t^3 - 15 t^4 + 6 t^5`` of normalised time ``tau`` in [0, 1]."""
    t = min(max(tau, 0.0), 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t * t)


def yaw_rotation(yaw: float) -> Rotation:
    """A rotation by ``yaw`` rad about the world z axis."""
    return Rotation.from_euler("z", yaw)


def nearest_symmetric_yaw(yaw: float, reference: float, period: float) -> float:
    """The angle ``yaw + k * period`` closest to ``reference`` (rad)."""
    return yaw + period * np.round((reference - yaw) / period)


def continuous_rotvec(rotation: Rotation, previous: np.ndarray | None) -> np.ndarray:
    """The axis-angle vector (3,) rad of ``rotation`` nearest to ``previous``; norm <= 2 pi.

    A rotation by the angle ``a`` in [0, pi] about the unit axis ``u`` is ``a u`` and also
    ``(a - 2 pi) u``. scipy gives the first, which jumps from ``~pi u`` to ``~-pi u`` where the
    rotation's angle passes pi: a gripper pointing straight down is turned by pi about a
    horizontal axis, so the experts' orientations lie at that boundary. Of the two, the one
    nearer ``previous`` (``None``: scipy's) keeps a sequence of actions continuous.
    """
    rotvec = rotation.as_rotvec()
    angle = float(np.linalg.norm(rotvec))
    if previous is None or angle < 1e-9:
        return rotvec
    other = rotvec * (1.0 - 2.0 * np.pi / angle)
    if np.linalg.norm(other - previous) < np.linalg.norm(rotvec - previous):
        return other
    return rotvec


class WaypointTracker:
    """Runs a sequence of phases and turns the reference pose into OSC_POSE actions.

    Args:
        phases: The plan.
        absolute: Emit absolute goal poses (for ``input_type="absolute"``, world frame) instead
            of normalised deltas.
    """

    def __init__(self, phases: Sequence[Phase], *, absolute: bool = False) -> None:
        if not phases:
            raise ValueError("a waypoint plan needs at least one phase")
        self.absolute = absolute
        self._last_rotvec: np.ndarray | None = None
        self.phases = tuple(phases)
        self.index = 0
        self._step = 0
        self._start: tuple[np.ndarray, Rotation] | None = None
        self._frozen: tuple[np.ndarray, Rotation] | None = None

    @property
    def phase(self) -> Phase:
        """The running phase (the last one once all have run)."""
        return self.phases[self.index]

    def act(self, eef_pos: np.ndarray, eef_rot: Rotation, env: Any) -> np.ndarray:
        """The action ``(7,)`` for this step; advances the phases.

        The delta action commands a fraction (gains) of the error between the reference one step
        ahead and the end effector, clipped to [-1, 1]. The absolute action is the goal pose that
        this delta action sets in robosuite's delta OSC (``eef + 0.05 m x delta`` and
        ``rotvec(0.5 rad x delta) * eef``, as robomimic's/Diffusion Policy's conversion of delta
        datasets to ``abs`` ones), its orientation as the axis-angle vector continuous with the
        previous action's (:func:`continuous_rotvec`): both modes move the arm alike.

        Args:
            eef_pos: End-effector position (3,) m, world frame.
            eef_rot: End-effector orientation.
            env: The env the targets read.
        """
        if self._start is None:
            self._start = (np.asarray(eef_pos, dtype=np.float64), eef_rot)
        target = self._target(env)
        phase = self.phase
        elapsed = self._step * CONTROL_DT
        if elapsed >= phase.duration + phase.hold and self.index < len(self.phases) - 1:
            error = float(np.linalg.norm(target[0] - eef_pos))
            waited = elapsed - phase.duration - phase.hold
            settled = phase.tolerance is None or error <= phase.tolerance or waited >= MAX_WAIT
            if settled and (phase.ready is None or phase.ready(env)):
                self._start, self._frozen, self._step = target, None, 0
                self.index += 1
                target, phase = self._target(env), self.phase
        ref_pos, ref_rot = self._reference(target, (self._step + 1) * CONTROL_DT)
        self._step += 1
        position = POSITION_GAIN * (ref_pos - eef_pos) / POSITION_SCALE
        rotation = ROTATION_GAIN * (ref_rot * eef_rot.inv()).as_rotvec() / ROTATION_SCALE
        delta = np.clip(np.concatenate([position, rotation]), -1.0, 1.0)
        if not self.absolute:
            return np.append(delta, phase.gripper).astype(np.float32)
        goal_pos = np.asarray(eef_pos) + POSITION_SCALE * delta[:3]
        goal_rot = Rotation.from_rotvec(ROTATION_SCALE * delta[3:]) * eef_rot
        self._last_rotvec = continuous_rotvec(goal_rot, self._last_rotvec)
        return np.concatenate([goal_pos, self._last_rotvec, [phase.gripper]]).astype(np.float32)

    def _target(self, env: Any) -> tuple[np.ndarray, Rotation]:
        if self.phase.freeze:
            if self._frozen is None:
                self._frozen = self.phase.target(env)
            return self._frozen
        return self.phase.target(env)

    def _reference(
        self, target: tuple[np.ndarray, Rotation], elapsed: float
    ) -> tuple[np.ndarray, Rotation]:
        assert self._start is not None
        tau = elapsed / max(self.phase.duration, CONTROL_DT)
        progress = minimum_jerk(tau)
        start_pos, start_rot = self._start
        position = start_pos + progress * (target[0] - start_pos)
        if self.phase.path_offset is not None:
            position = position + self.phase.path_offset(tau)
        rotations = Rotation.concatenate([start_rot, target[1]])
        return position, Slerp([0.0, 1.0], rotations)(progress)
