"""Cartesian control of the RM65: TCP delta pose -> joint targets by damped least squares.

This is the interface a real RM65 driver takes (a TCP pose increment per control period plus a
gripper command); only the conversion to joint targets happens here. The IK is our own damped
least squares on MuJoCo's site Jacobian (a 6 x 6 solve per iteration, no QP), with the official
joint ranges and joint speed limits: the joint step is scaled down uniformly (keeping its
direction) until no joint exceeds its speed limit over one control period.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from kan_policy.envs.rm65.kinematics import JOINT_LIMITS, JOINT_SPEED_LIMITS, N_JOINTS

_LIMIT_MARGIN = 0.01  # rad kept free at each joint limit
_DAMPING = 0.05  # DLS damping (m or rad): bounds the step near singularities
_ITERATIONS = 3
_ROTATION_WEIGHT = 0.5  # m per rad in the pose error


@dataclass(frozen=True)
class JointCommand:
    """The result of one IK solve.

    Attributes:
        target: Joint targets (6,) rad at the end of the control period.
        speed_clipped: The step was scaled down to respect the joint speed limits.
    """

    target: np.ndarray
    speed_clipped: bool


def rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3,) rad of a rotation matrix (3, 3)."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, dtype=np.float64).ravel())
    velocity = np.empty(3)
    mujoco.mju_quat2Vel(velocity, quat, 1.0)
    return velocity


def rotation_matrix(vector: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of an axis-angle vector (3,) rad."""
    angle = float(np.linalg.norm(vector))
    if angle < 1e-12:
        return np.eye(3)
    quat = np.empty(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(vector, dtype=np.float64) / angle, angle)
    matrix = np.empty(9)
    mujoco.mju_quat2Mat(matrix, quat)
    return matrix.reshape(3, 3)


class DifferentialIK:
    """Joint targets that move a site towards a target pose within the arm's limits.

    Args:
        model: The scene's model (arm joints ``joint1..6`` first in ``qpos``).
        site: Name of the controlled site (the TCP).
        control_dt: Control period in seconds (the speed limits' horizon).
    """

    def __init__(self, model: mujoco.MjModel, site: str, control_dt: float) -> None:
        self._model = model
        self._data = mujoco.MjData(model)
        self._site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        self._qadr = [model.jnt_qposadr[model.joint(f"joint{i + 1}").id] for i in range(N_JOINTS)]
        self._vadr = [model.jnt_dofadr[model.joint(f"joint{i + 1}").id] for i in range(N_JOINTS)]
        self._max_step = JOINT_SPEED_LIMITS * control_dt
        self._low = -JOINT_LIMITS + _LIMIT_MARGIN
        self._high = JOINT_LIMITS - _LIMIT_MARGIN
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def site_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Site position (3,) m and rotation (3, 3) at arm joint angles ``q`` (kinematics only)."""
        self._data.qpos[self._qadr] = q
        mujoco.mj_kinematics(self._model, self._data)
        return self._data.site_xpos[self._site].copy(), self._data.site_xmat[self._site].reshape(
            3, 3
        ).copy()

    def solve(
        self, q: np.ndarray, position: np.ndarray, rotation: np.ndarray, *, limit_speed: bool = True
    ) -> JointCommand:
        """Joint targets near ``q`` (6,) rad that bring the site to ``position``/``rotation``.

        An unreachable target leaves the site at the closest pose the damped iterations find;
        the result is always finite and inside the joint ranges.
        """
        q = np.asarray(q, dtype=np.float64)
        solution = q.copy()
        weights = np.array([1.0, 1.0, 1.0, _ROTATION_WEIGHT, _ROTATION_WEIGHT, _ROTATION_WEIGHT])
        for _ in range(_ITERATIONS):
            current, current_rotation = self.site_pose(solution)
            error = np.concatenate(
                [position - current, rotation_vector(rotation @ current_rotation.T)]
            )
            mujoco.mj_comPos(self._model, self._data)
            mujoco.mj_jacSite(self._model, self._data, self._jacp, self._jacr, self._site)
            jacobian = np.vstack([self._jacp[:, self._vadr], self._jacr[:, self._vadr]])
            jacobian = weights[:, None] * jacobian
            gram = jacobian @ jacobian.T + _DAMPING**2 * np.eye(6)
            solution = np.clip(
                solution + jacobian.T @ np.linalg.solve(gram, weights * error),
                self._low,
                self._high,
            )
        step = solution - q
        scale = float(np.max(np.abs(step) / self._max_step)) if limit_speed else 0.0
        if scale > 1.0:
            return JointCommand(q + step / scale, True)
        return JointCommand(solution, False)
