"""The RM65 tabletop env base: the scene, the Cartesian action, proprioception and rendering.

A task (`push_cup`, `sort`, `give`) subclasses :class:`RM65Env` and supplies its objects, start
draw, observations, info and success rule; the class docstring of each task is its spec.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import EzPickle

from kan_policy.envs.rm65.controller import DifferentialIK, rotation_matrix
from kan_policy.envs.rm65.kinematics import JOINT_LIMITS, N_JOINTS
from kan_policy.envs.rm65.mjcf import FINGER_STROKE, TIMESTEP, scene_xml
from kan_policy.envs.seeding import check_seed_range

#: Action bounds per control step: TCP translation (m), TCP rotation vector (rad), gripper.
MAX_TRANSLATION_STEP = 0.03
MAX_ROTATION_STEP = 0.2
#: Where a commanded TCP position is clipped to, base frame, m (x, y, z lows; x, y, z highs).
WORKSPACE_LOW = np.array([0.1, -0.45, 0.015])
WORKSPACE_HIGH = np.array([0.7, 0.45, 0.6])
#: The TCP's start pose: position (m) and "pointing down" (tool z = -world z, tool x = world x,
#: so the fingers open along world y).
HOME_TCP = np.array([0.3, 0.0, 0.25])
TOOL_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
_HOME_GUESS = np.array([0.0, -0.4, -1.9, 0.0, -0.84, 0.0])  # rad: elbow up, flange down
_JOINT_OBS_MARGIN = 0.05  # rad beyond the joint range (the limits are soft constraints)
_SETTLE_STEPS = 100  # physics steps after placing the objects at reset (0.2 s)
CAMERAS = ("scene", "wrist")


def home_joint_angles(ik: DifferentialIK) -> np.ndarray:
    """The joint angles (6,) rad of the home TCP pose (IK from an elbow-up guess)."""
    q = _HOME_GUESS.copy()
    for _ in range(10):
        q = ik.solve(q, HOME_TCP, TOOL_DOWN, limit_speed=False).target
    return q


class RM65Env(gym.Env, EzPickle):
    r"""Base of the RM65 tasks: what they share (a task's own docstring is the rest of its spec).

    ## Action Space
    `Box(low, high, (7,), float32)`: a TCP pose increment per control step and a gripper command,
    the interface of a real RM65 driver (TCP delta pose + gripper at 10/20 Hz). The increment
    applies to the commanded TCP pose (the pose of the current joint command, which the stiff
    servos track within millimetres); the target position is clipped to the workspace box
    x 0.1-0.7, y -0.45-0.45, z 0.015-0.6 m and converted to joint targets by damped least
    squares within the official joint ranges. Out-of-box values are clipped to the box; a joint
    step beyond the official joint speed limits is scaled down (its direction kept); both are
    reported in `info["action_clipped"]`. NaN/inf or a shape other than (7,) raise
    `ValueError`; stepping before `reset` or after the episode ended raises
    `gymnasium.error.ResetNeeded`. An unreachable target leaves the arm at the closest pose the
    solver finds, never NaN.

    | Num | Action                          | Min   | Max  | Type (Unit) |
    |-----|---------------------------------|-------|------|-------------|
    | 0-2 | TCP translation x, y, z         | -0.03 | 0.03 | position (m) |
    | 3-5 | TCP rotation vector (base axes) | -0.2  | 0.2  | angle (rad) |
    | 6   | gripper: -1 open .. +1 closed   | -1    | 1    | command (1) |

    ## Proprioception
    The first entries of every task's observation (float64 boxes):

    | Key           | Shape | Unit | Meaning |
    |---------------|-------|------|---------|
    | joint_pos     | 6     | rad  | joint angles (MDH zero) |
    | tcp_pos       | 3     | m    | TCP position |
    | tcp_quat      | 4     | 1    | TCP orientation (w, x, y, z), w >= 0 |
    | gripper_width | 1     | m    | distance between the finger pads |

    ## Arguments
    | Parameter     | Type        | Default | Description |
    |---------------|-------------|---------|-------------|
    | render_mode   | str or None | None    | None or "rgb_array" |
    | render_camera | str         | "scene" | "scene" (fixed) or "wrist" camera |
    | render_width  | int         | 320     | rendered image width (px) |
    | render_height | int         | 240     | rendered image height (px) |

    As in Gymnasium's MuJoCo envs, `model` and `data` are the scene's `MjModel`/`MjData`.
    Subclasses set ``control_hz`` and implement `_objects_xml`, `_task_spaces`,
    `_place_objects`, `_task_observation`, `_task_info` and `_evaluate`.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}
    control_hz: ClassVar[int] = 10

    def __init__(
        self,
        render_mode: str | None = None,
        render_camera: str = "scene",
        render_width: int = 320,
        render_height: int = 240,
    ) -> None:
        EzPickle.__init__(self, render_mode, render_camera, render_width, render_height)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if render_camera not in CAMERAS:
            raise ValueError(f"render_camera must be one of {CAMERAS}, got {render_camera!r}")
        for name, value in (("render_width", render_width), ("render_height", render_height)):
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 1024:
                raise ValueError(f"{name} must be an int in [1, 1024], got {value!r}")
        self.render_mode, self.render_camera = render_mode, render_camera
        self.render_width, self.render_height = render_width, render_height
        objects, assets, extra = self._objects_xml()
        self.model = mujoco.MjModel.from_xml_string(scene_xml(objects, assets, extra))
        self.model.vis.global_.offwidth = max(render_width, 1)
        self.model.vis.global_.offheight = max(render_height, 1)
        self.data = mujoco.MjData(self.model)
        self.control_dt = 1.0 / self.control_hz
        self._n_substeps = round(self.control_dt / TIMESTEP)
        self._ik = DifferentialIK(self.model, "tcp", self.control_dt)
        self._home = home_joint_angles(self._ik)
        self._tcp = self.model.site("tcp").id
        self._arm_qpos = np.arange(N_JOINTS)  # joint1..6 are the first joints of the scene
        self._finger_qpos = [
            self.model.jnt_qposadr[self.model.joint(f"{side}_finger_slide").id]
            for side in ("left", "right")
        ]
        self._gripper_actuator = self.model.actuator("gripper").id
        self._command = self._home.copy()
        self._renderer: mujoco.Renderer | None = None
        self._needs_reset = True
        self.reset_seed: int | None = None  # the seed of the latest reset (None: unseeded)

        high = np.concatenate(
            [np.full(3, MAX_TRANSLATION_STEP), np.full(3, MAX_ROTATION_STEP), [1.0]]
        ).astype(np.float32)
        self.action_space = spaces.Box(-high, high, dtype=np.float32)
        joint_high = JOINT_LIMITS + _JOINT_OBS_MARGIN
        self.observation_space = spaces.Dict(
            {
                "joint_pos": spaces.Box(-joint_high, joint_high, dtype=np.float64),
                "tcp_pos": spaces.Box(-1.2, 1.2, (3,), np.float64),
                "tcp_quat": spaces.Box(-1.0, 1.0, (4,), np.float64),
                "gripper_width": spaces.Box(0.0, 2 * FINGER_STROKE + 0.005, (1,), np.float64),
                **self._task_spaces(),
            }
        )

    # --- what a task supplies -------------------------------------------------------------------
    def _objects_xml(self) -> tuple[str, str, str]:
        """``(worldbody objects, assets, extra top-level elements)`` of the task's MJCF."""
        raise NotImplementedError

    def _task_spaces(self) -> dict[str, spaces.Box]:
        """Observation spaces of the task's entries."""
        raise NotImplementedError

    def _place_objects(self, rng: np.random.Generator) -> None:
        """Draw the task's start state into ``self.data`` (arm at home, before settling)."""
        raise NotImplementedError

    def _task_observation(self) -> dict[str, np.ndarray]:
        """The task's observation entries."""
        raise NotImplementedError

    def _task_info(self) -> dict[str, Any]:
        """The task's ``info`` entries (after reset and after every step)."""
        raise NotImplementedError

    def _evaluate(self) -> tuple[bool, bool]:
        """``(success, failure)`` after a step; either ends the episode."""
        raise NotImplementedError

    def _before_physics_step(self, time: float) -> None:
        """Called before each physics step (e.g. to move a mocap body); ``time`` in s."""

    # --- shared state ---------------------------------------------------------------------------
    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The TCP position (3,) m and rotation (3, 3) in the base frame."""
        return self.data.site_xpos[self._tcp].copy(), self.data.site_xmat[self._tcp].reshape(3, 3)

    def commanded_tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The TCP pose of the current joint command (what the next action's delta applies to)."""
        return self._ik.site_pose(self._command)

    def gripper_width(self) -> float:
        """Distance between the finger pads, m."""
        return float(np.clip(self.data.qpos[self._finger_qpos].sum(), 0.0, None))

    def _observation(self) -> dict[str, np.ndarray]:
        position, rotation = self.tcp_pose()
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, rotation.ravel())
        return {
            "joint_pos": self.data.qpos[self._arm_qpos].copy(),
            "tcp_pos": position,
            "tcp_quat": quat if quat[0] >= 0 else -quat,
            "gripper_width": np.array([self.gripper_width()]),
            **self._task_observation(),
        }

    def _info(self, success: bool, clipped: bool) -> dict[str, Any]:
        return {
            "tcp_position": self.tcp_pose()[0],
            "is_success": np.bool_(success),
            "action_clipped": np.bool_(clipped),
            **self._task_info(),
        }

    def _set_gripper(self, command: float) -> None:
        self.data.ctrl[self._gripper_actuator] = FINGER_STROKE * (1.0 - command) / 2.0

    def _physics_step(self) -> None:
        self._before_physics_step(float(self.data.time))
        mujoco.mj_step(self.model, self.data)

    # --- Gymnasium API --------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Starts an episode from the task's start draw (see the task's docstring)."""
        if seed is not None:
            check_seed_range(seed)
        super().reset(seed=seed)
        self.reset_seed = seed
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._arm_qpos] = self._home
        self.data.ctrl[:N_JOINTS] = self._home
        self._command = self._home.copy()
        self._set_gripper(-1.0)
        self._place_objects(self.np_random)
        mujoco.mj_forward(self.model, self.data)
        for _ in range(_SETTLE_STEPS):
            self._physics_step()
        self._needs_reset = False
        return self._observation(), self._info(False, False)

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Moves the TCP by the action's delta pose over one control period (see the spec)."""
        if self._needs_reset:
            raise ResetNeeded("call reset() before step() (and after an episode ended)")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"action must have shape {self.action_space.shape}, got {action.shape}"
            )
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action}")
        bounded = np.clip(action, self.action_space.low, self.action_space.high)
        clipped = bool(np.any(bounded != action))
        position, rotation = self.commanded_tcp_pose()
        target = np.clip(position + bounded[:3], WORKSPACE_LOW, WORKSPACE_HIGH)
        command = self._ik.solve(self._command, target, rotation_matrix(bounded[3:6]) @ rotation)
        start, self._command = self._command, command.target
        self._set_gripper(float(bounded[6]))
        for fraction in np.arange(1, self._n_substeps + 1) / self._n_substeps:
            self.data.ctrl[:N_JOINTS] = start + fraction * (command.target - start)
            self._physics_step()
        success, failure = (bool(flag) for flag in self._evaluate())
        self._needs_reset = success or failure
        info = self._info(success, clipped or command.speed_clipped)
        return self._observation(), float(success), success or failure, False, info

    def render(self) -> np.ndarray | None:
        """An RGB frame ``(render_height, render_width, 3)`` uint8 from ``render_camera``."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.render_height, self.render_width)
        self._renderer.update_scene(self.data, camera=self.render_camera)
        return self._renderer.render().copy()

    def close(self) -> None:
        """Releases the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
