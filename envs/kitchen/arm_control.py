"""Cartesian control of the kitchen's Franka arm: damped least-squares IK and timed pose paths."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

ARM_DOF = 7
#: The gripper frame (``end_effector`` site) pointing forward (+y), fingers apart along x.
#: Columns: site x = world z, site y = world x, site z (approach) = world y.
FORWARD = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])

#: ``path(s) -> (position (3,) m, rotation (3, 3))`` for a path parameter ``s`` in [0, 1].
PosePath = Callable[[float], tuple[np.ndarray, np.ndarray]]


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """The rotation matrix of ``angle`` rad about the unit ``axis`` (3,)."""
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=np.float64), float(angle))
    matrix = np.zeros(9)
    mujoco.mju_quat2Mat(matrix, quat)
    return matrix.reshape(3, 3)


def orientation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3,) rad that rotates ``current`` onto ``target`` (world frame)."""
    q_target, q_current, q_error = np.zeros(4), np.zeros(4), np.zeros(4)
    mujoco.mju_mat2Quat(q_target, target.ravel())
    mujoco.mju_mat2Quat(q_current, current.ravel())
    mujoco.mju_negQuat(q_current, q_current)
    mujoco.mju_mulQuat(q_error, q_target, q_current)
    velocity = np.zeros(3)
    mujoco.mju_quat2Vel(velocity, q_error, 1.0)
    return velocity


def minimum_jerk(u: float) -> float:
    """Minimum-jerk time scaling ``10u^3 - 15u^4 + 6u^5`` of ``u`` in [0, 1] (clipped)."""
    u = min(max(u, 0.0), 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u * u)


def line(start: np.ndarray, end: np.ndarray, r_start: np.ndarray, r_end: np.ndarray) -> PosePath:
    """A straight path with the orientation turned at a constant rate (about one axis)."""
    axis_angle = orientation_error(r_end, r_start)
    angle = float(np.linalg.norm(axis_angle))
    axis = axis_angle / angle if angle > 1e-9 else np.array([0.0, 0.0, 1.0])

    def path(s: float) -> tuple[np.ndarray, np.ndarray]:
        return start + s * (end - start), rotation_about(axis, s * angle) @ r_start

    return path


def arc(
    start: np.ndarray, rotation: np.ndarray, pivot: np.ndarray, axis: np.ndarray, angle: float
) -> PosePath:
    """The path of a point and frame rigidly turned by ``angle`` rad about a hinge line."""

    def path(s: float) -> tuple[np.ndarray, np.ndarray]:
        turn = rotation_about(axis, s * angle)
        return pivot + turn @ (start - pivot), turn @ rotation

    return path


class ArmIK:
    """Damped least-squares IK of the ``end_effector`` site over the 7 arm joints.

    Each iteration solves ``(J Jᵀ + λ² I) y = e`` for the 6-D pose error ``e`` (position m,
    orientation rad, orientation weighted by ``rotation_weight``), adds a null-space pull towards
    ``posture``, steps ``dq = Jᵀ y`` (at most ``max_step`` rad per joint) and clips to the joint
    limits. Works on a private `mujoco.MjData`; the simulation is untouched.

    Args:
        model: The kitchen model.
        posture: ``(7,)`` preferred arm configuration (rad).
        damping: ``λ``.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        posture: np.ndarray,
        *,
        site: str = "end_effector",
        damping: float = 0.05,
        rotation_weight: float = 0.5,
        posture_gain: float = 0.05,
        max_step: float = 0.2,
    ) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        self.posture = np.asarray(posture, dtype=np.float64)
        self.damping, self.rotation_weight = damping, rotation_weight
        self.posture_gain, self.max_step = posture_gain, max_step
        self.low, self.high = model.jnt_range[:ARM_DOF, 0], model.jnt_range[:ARM_DOF, 1]
        self._jac_pos, self._jac_rot = np.zeros((3, model.nv)), np.zeros((3, model.nv))

    def pose(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Site position (3,) and rotation (3, 3) at the model configuration ``qpos``."""
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        rotation = self.data.site_xmat[self.site].reshape(3, 3).copy()  # not a view: reused
        return self.data.site_xpos[self.site].copy(), rotation

    def solve(
        self,
        qpos: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray,
        iterations: int = 8,
    ) -> tuple[np.ndarray, float]:
        """Arm joints (7,) reaching the pose from the full ``qpos`` (30,), and the pose error."""
        q = np.array(qpos, dtype=np.float64)
        weight = np.array([1.0, 1.0, 1.0, *([self.rotation_weight] * 3)])
        error_norm = np.inf
        for _ in range(iterations):
            self.data.qpos[:] = q
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_comPos(self.model, self.data)
            x = self.data.site_xpos[self.site]
            r = self.data.site_xmat[self.site].reshape(3, 3)
            error = np.concatenate([position - x, orientation_error(rotation, r)]) * weight
            error_norm = float(np.linalg.norm(error))
            mujoco.mj_jacSite(self.model, self.data, self._jac_pos, self._jac_rot, self.site)
            jac = np.vstack([self._jac_pos[:, :ARM_DOF], self._jac_rot[:, :ARM_DOF]])
            jac *= weight[:, None]
            inverse = jac.T @ np.linalg.inv(jac @ jac.T + self.damping**2 * np.eye(6))
            step = inverse @ error
            null = np.eye(ARM_DOF) - inverse @ jac
            step += null @ (self.posture_gain * (self.posture - q[:ARM_DOF]))
            step = np.clip(step, -self.max_step, self.max_step)
            q[:ARM_DOF] = np.clip(q[:ARM_DOF] + step, self.low, self.high)
            if error_norm < 1e-4 and np.linalg.norm(error[3:]) < 1e-3:
                break
        return q[:ARM_DOF], error_norm


@dataclass
class Segment:
    """A timed piece of motion: the pose follows ``path(minimum_jerk(t / steps))``.

    Attributes:
        path: The pose path; None: hold the pose the gripper has when the segment starts (or,
            with ``joints``, move in joint space).
        steps: Duration in control steps.
        grip: Finger opening (m per finger, 0-0.04) during the segment.
        done: Optional early exit: the segment ends once ``done()`` is true.
        joints: Target arm joints (7,) of a joint-space move from the configuration the arm has
            when the segment starts (free-space travel: smooth and always feasible).
        settle: After ``steps``, hold the end pose up to this many more steps until the arm has
            caught up with it (every joint within the expert's tolerance) or ``done()``.
        via: Optional arm joints (7,) a joint-space move passes through halfway (`via_curve`).
    """

    path: PosePath | None
    steps: int
    grip: float
    done: Callable[[], bool] | None = None
    joints: np.ndarray | None = None
    settle: int = 0
    via: np.ndarray | None = None


def via_curve(start: np.ndarray, via: np.ndarray, end: np.ndarray, s: float) -> np.ndarray:
    """The quadratic Bézier from ``start`` to ``end`` that passes through ``via`` at ``s = 0.5``."""
    control = 2.0 * via - 0.5 * (start + end)
    return (1.0 - s) ** 2 * start + 2.0 * s * (1.0 - s) * control + s**2 * end
