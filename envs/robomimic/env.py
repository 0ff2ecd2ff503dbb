"""robomimic's tasks on robosuite as Gymnasium envs (low-dim observations)."""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import EzPickle

from kan_policy.envs.array_checks import finite_vector
from kan_policy.envs.robomimic.task import (
    ABSOLUTE,
    ACTION_MODES,
    CONTROL_FREQ,
    DELTA,
    OBJECT_KEY,
    ROBOT,
    ROBOT_REACH,
    TASKS_BY_MODE,
    RobomimicTask,
    eef_shape,
)
from kan_policy.envs.seeding import check_seed_range

#: robosuite's observation key holding robomimic's ``object`` entry.
ROBOSUITE_OBJECT_KEY = "object-state"
#: The box of a normalised action entry (OSC delta, gripper): robosuite's ``input_min/max``.
NORMALISED_LOW, NORMALISED_HIGH = -1.0, 1.0
#: rad: the bound of each axis-angle entry of an absolute action (see `absolute_action_bounds`).
ROTVEC_BOUND = 2.0 * np.pi
_ROBOSUITE_LOGGER = "robosuite_logs"
#: NumPy global seed the MJCF model is built under: robosuite draws object sizes (Lift's cube)
#: when the env is made, so without it two envs of one task differ whatever the reset seed.
MODEL_BUILD_SEED = 0
# Printed by `import robosuite`: optional packages this suite does not use, and the optional
# private macro file (shared/docs/environments.md §5: harmless).
_IMPORT_NOTICES = (
    "Could not import robosuite_models",
    "Could not load the mink-based",
    "No private macro file found",
    "It is recommended to use a private macro file",
    "To setup, run:",
)


def robosuite_kwargs(
    env_name: str, *, offscreen: bool = False, action_mode: str = DELTA
) -> dict[str, Any]:
    """The ``robosuite.make`` keyword arguments of a task (robomimic's ``env_kwargs``).

    A Panda per arm (Transport: two, ``env_configuration="opposed"``), the BASIC composite
    controller (OSC_POSE, GRIP gripper), 20 Hz, sparse reward, object observations, no camera
    observations, ``hard_reset=False`` and ``ignore_done=True`` (the wrapper ends episodes).
    The OSC takes BASIC's delta input in the arm's base frame, or with ``action_mode="absolute"``
    absolute target poses in the world frame (``input_type="absolute"``,
    ``input_ref_frame="world"``: robomimic's robosuite-1.4 ``abs`` datasets' frame).

    Args:
        env_name: A robosuite env name of :data:`~kan_policy.envs.robomimic.task.TASKS`
            (``"absolute"``: of :data:`~kan_policy.envs.robomimic.task.ABS_TASKS`).
        offscreen: Create the offscreen renderer (for ``render()``).
        action_mode: ``"delta"`` or ``"absolute"``.
    """
    task = _task(env_name, action_mode)
    controller = import_robosuite().load_composite_controller_config(controller="BASIC")
    # The arm's parts only (robosuite warns about each configured part a robot lacks); robosuite
    # gives each robot of a two-arm env a copy of this config.
    controller["body_parts"] = {"right": controller["body_parts"]["right"]}
    if action_mode == ABSOLUTE:
        # robosuite 1.5's OSC ignores input_min/max and output_min/max for absolute input.
        controller["body_parts"]["right"].update(input_type=ABSOLUTE, input_ref_frame="world")
    configuration = {}
    if task.env_configuration is not None:
        configuration["env_configuration"] = task.env_configuration
    return {
        "env_name": env_name,
        "robots": [ROBOT] * task.arms,
        **configuration,
        "controller_configs": controller,
        "control_freq": CONTROL_FREQ,
        "reward_shaping": False,
        "use_object_obs": True,
        "use_camera_obs": False,
        "has_renderer": False,
        "has_offscreen_renderer": offscreen,
        "ignore_done": True,
        "hard_reset": False,
    }


def make_robosuite_env(**kwargs: Any) -> Any:
    """``robosuite.make(**kwargs)`` without robosuite's import-time and per-env log notices."""
    robosuite = import_robosuite()
    return robosuite.make(**kwargs)


def import_robosuite() -> Any:
    """``import robosuite`` (headless EGL rendering unless ``MUJOCO_GL`` is set), quietly."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    logger = logging.getLogger(_ROBOSUITE_LOGGER)
    if not any(isinstance(f, _DropNotices) for f in logger.filters):
        logger.addFilter(_DropNotices())
    import robosuite

    logger.setLevel(logging.WARNING)  # robosuite sets INFO: a line per controller loaded
    return robosuite


def absolute_action_bounds(robosuite_env: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` (7,) of a one-arm absolute action, from the robot and the table.

    The target position lies in the box ahead of the arm's base ``b`` reaching as far as the
    Panda does (``R`` = :data:`~kan_policy.envs.robomimic.task.ROBOT_REACH`) and not below the
    table top ``t``: ``x in [b_x, b_x + R]``, ``y in [b_y - R, b_y + R]``,
    ``z in [t, b_z + R]``; each axis-angle entry in ``[-2 pi, 2 pi]`` (every rotation has an
    axis-angle vector of norm at most pi, and one continuous with a nearby rotation's of norm at
    most 2 pi: :func:`~kan_policy.envs.robomimic.waypoints.continuous_rotvec`); the gripper
    command in ``[-1, 1]``.
    """
    (robot,) = robosuite_env.robots
    base = np.asarray(robot.base_pos, dtype=np.float64)
    table_z = float(robosuite_env.model.mujoco_arena.table_top_abs[2])
    turn = ROTVEC_BOUND
    low = [base[0], base[1] - ROBOT_REACH, table_z, -turn, -turn, -turn, NORMALISED_LOW]
    high = [base[0] + ROBOT_REACH, base[1] + ROBOT_REACH, base[2] + ROBOT_REACH]
    high += [turn, turn, turn, NORMALISED_HIGH]
    return np.array(low), np.array(high)


class _DropNotices(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith(_IMPORT_NOTICES)


def restore_state(robosuite_env: Any, state: np.ndarray) -> dict[str, np.ndarray]:
    """Sets a flattened MuJoCo state of a freshly reset robosuite env, as if reset had drawn it.

    robosuite's reset loads the controllers after placing the arm and before opening the
    gripper: the OSC keeps the arm's joints of that moment as its nullspace target and the
    gripper's state in its first mass matrix. The controllers are reloaded the same way here
    (gripper joints at the model's ``qpos0`` while loading), so an episode replayed from its
    recorded initial state repeats exactly. A mid-episode state restores the simulation, not
    the controllers' history (the nullspace target, the gripper's ramped command).

    Args:
        robosuite_env: A robosuite env of the state's model, just reset.
        state: ``(1 + nq + nv,)`` ``[time, qpos, qvel]``.

    Returns:
        robosuite's observation dict of the restored state.
    """
    sim = robosuite_env.sim
    sim.set_state_from_flattened(state)
    for robot in robosuite_env.robots:
        grippers = [
            i
            for arm in robot.arms
            if robot.has_gripper[arm]
            for i in robot._ref_gripper_joint_pos_indexes[arm]
        ]
        opened = sim.data.qpos[grippers].copy()
        sim.data.qpos[grippers] = sim.model.qpos0[grippers]
        sim.forward()
        robot._load_controller()
        sim.data.qpos[grippers] = opened
        robot.composite_controller.update_state()
        robot.composite_controller.reset()
    sim.forward()
    return sensed_observations(robosuite_env)


def sensed_observations(robosuite_env: Any) -> dict[str, np.ndarray]:
    """The robosuite observation dict of the current simulation state.

    robosuite's relative sensors (e.g. ``Can_to_robot0_eef_pos``) read the other sensors'
    values of the previous update from a cache, which a reset empties (robosuite's reset returns
    zeros there); a second update makes every entry describe the current state.
    """
    robosuite_env._get_observations(force_update=True)
    return robosuite_env._get_observations(force_update=True)


@contextlib.contextmanager
def _global_numpy_seed(seed: int) -> Iterator[None]:
    """Seeds NumPy's global RNG for the block and restores its state afterwards.

    robosuite 1.5 draws object placements and the arm's initial-joint noise from the global
    ``np.random``; seeding it around ``reset`` makes resets deterministic without leaking.
    """
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(saved)


class RobomimicEnv(gym.Env, EzPickle):
    r"""robomimic's Lift, Can, Square, Transport and Tool Hang on robosuite 1.5 (low-dim obs).

    ## Description
    Panda arms with their parallel grippers at a table (robosuite 1.5.1, MuJoCo 3.3.7-3.9),
    as in robomimic's datasets and Diffusion Policy's low-dim robomimic experiments. `env_name`
    picks the task: `"Lift"` (`KP/Lift-v0`: lift the cube above the table), `"PickPlaceCan"`
    (`KP/Can-v0`: put the can into its bin quadrant), `"NutAssemblySquare"` (`KP/Square-v0`:
    put the square nut onto its peg), `"TwoArmTransport"` (`KP/Transport-v0`, two arms: lift
    the lid off the start bin, take out the hammer and hand it over into the target bin, and
    move the trash cube from the target bin into the trash bin) or `"ToolHang"`
    (`KP/ToolHang-v0`: insert the frame into the stand, then hang the tool on it). One arm,
    except Transport: two arms facing each other across the table (robosuite's
    `env_configuration="opposed"`, robomimic's "single-arm-opposed"; arm 0 at y = -0.81 m,
    arm 1 at y = +0.81 m). Control at 20 Hz (0.05 s per `step`, 25 physics substeps of 2 ms)
    through robosuite's BASIC composite controller per arm: OSC_POSE (kp 150, critical
    damping, input relative to the current end-effector pose, in that arm's base frame) and
    the GRIP gripper controller. A one-arm base frame is parallel to the world
    frame; Transport's are turned about z so that each arm's +x points across the table
    (arm 0: world +y, arm 1: world -y). With `action_mode="absolute"` (`KP/LiftAbs-v0`,
    `KP/CanAbs-v0`, `KP/SquareAbs-v0`: the one-arm tasks with a scripted expert, datasets
    `lift_abs`, `can_abs`, `square_abs`) the OSC takes absolute target poses of the grip site
    in the world frame instead (robosuite's `input_type="absolute"`,
    `input_ref_frame="world"`), as robomimic's and Diffusion Policy's `abs` datasets (recorded
    on robosuite 1.4, whose absolute OSC input is in the world frame). No camera observations
    are computed; the offscreen renderer exists only with `render_mode="rgb_array"`.

    ## Action Space
    `action_mode="delta"` (the default): `Box(-1.0, 1.0, (7,), float32)`; Transport
    `Box(-1.0, 1.0, (14,), float32)`: the seven entries below for arm 0, then for arm 1
    (robosuite's order). In either mode values outside the box are clipped to it; NaN/inf or
    another shape raises `ValueError`.

    | Num | Action                                   | Min | Max | Type (Unit) |
    |-----|------------------------------------------|-----|-----|-------------|
    | 0-2 | end-effector position change x, y, z     | -1  | 1   | 1 = 0.05 m |
    | 3-5 | end-effector rotation change (axis-angle) | -1  | 1   | 1 = 0.5 rad |
    | 6   | gripper                                  | -1  | 1   | +1 closes, -1 opens |

    `action_mode="absolute"`: `Box(low, high, (7,), float32)`, the grip site's target pose in
    the world frame (the frame of `robot0_eef_pos`) and the gripper command. The position box
    lies ahead of the arm's base `b` (robosuite's `robots[0].base_pos`) as far as the Panda
    reaches (`R` = 0.855 m) and not below the table top `t` (the arena's `table_top_abs`);
    orientation: the axis-angle vector `a u` (angle `a`, unit axis `u`) of the rotation from
    the world frame to the grip site's frame, of any norm (`(a - 2 pi) u` is the same rotation:
    the experts pick, of the two, the one continuous with their previous action, since a
    gripper pointing down is turned by about pi, where scipy's `a u` flips sign).

    | Num | Action                                   | Min      | Max      | Type (Unit) |
    |-----|------------------------------------------|----------|----------|-------------|
    | 0-2 | target position x, y, z                  | see below | see below | m (world frame) |
    | 3-5 | target orientation (axis-angle)          | -2 pi    | 2 pi     | rad (world frame) |
    | 6   | gripper                                  | -1       | 1        | +1 closes, -1 opens |

    | Task   | b                     | t    | x             | y              | z            |
    |--------|-----------------------|------|---------------|----------------|--------------|
    | Lift   | (-0.56, 0.0, 0.912)   | 0.8  | -0.56, 0.295  | -0.855, 0.855  | 0.8, 1.767   |
    | Can    | (-0.5, -0.1, 0.912)   | 0.8  | -0.5, 0.355   | -0.955, 0.755  | 0.8, 1.767   |
    | Square | (-0.56, 0.0, 0.912)   | 0.82 | -0.56, 0.295  | -0.855, 0.855  | 0.82, 1.767  |

    (x in [b_x, b_x + R], y in [b_y - R, b_y + R], z in [t, b_z + R], m.) An action equal to the
    current pose (`robot0_eef_pos` and the grip site's orientation) holds the arm still.

    ## Observation Space
    `Dict` of robomimic's low-dim keys, each a float64 `Box(-inf, inf)`; the suite flattens it in
    this order (Diffusion Policy's `obs_keys`): 19-D for Lift, 23-D for Can and Square, 59-D for
    Transport, 53-D for Tool Hang (- : no such key).

    | Key                 | Lift | Can | Square | Transport | ToolHang | Unit          |
    |---------------------|------|-----|--------|-----------|----------|---------------|
    | object              | 10   | 14  | 14     | 41        | 44       | m, quaternion |
    | robot0_eef_pos      | 3    | 3   | 3      | 3         | 3        | m             |
    | robot0_eef_quat     | 4    | 4   | 4      | 4         | 4        | quaternion    |
    | robot0_gripper_qpos | 2    | 2   | 2      | 2         | 2        | m             |
    | robot1_eef_pos      | -    | -   | -      | 3         | -        | m             |
    | robot1_eef_quat     | -    | -   | -      | 4         | -        | quaternion    |
    | robot1_gripper_qpos | -    | -   | -      | 2         | -        | m             |

    `object` is robosuite's `object-state`: for Lift the cube position (3), quaternion (4) and
    gripper-to-cube vector (3); for Can and Square the object position (3), quaternion (4),
    and its position (3) and quaternion (4) in the end-effector frame; for Transport the
    payload (hammer), trash and lid-handle positions and quaternions (21), the target- and
    trash-bin positions (6), the flags payload-in-target-bin and trash-in-trash-bin (2), and
    the vectors from gripper 0 to the payload and the lid handle and from gripper 1 to the
    payload and the trash (12); for Tool Hang, for the stand's base, the frame and the tool in
    turn, its position (3) and quaternion (4) in the end-effector frame, then in the world
    frame (42), and the flags frame-assembled and tool-on-frame (2). `robotN_eef_pos` is arm
    N's grip site in the world frame, `robotN_eef_quat` its orientation (x, y, z, w), and
    `robotN_gripper_qpos` its two finger joints.

    ## Rewards
    robosuite's sparse reward: 1.0 after a step that ends in success, else 0.0.

    ## Success Criteria
    robosuite's `_check_success()` after the step: Lift, the cube's bottom more than 4 cm above
    the table; Can, the can inside its bin quadrant; Square, the nut around its peg; Transport,
    the payload in the target bin and the trash in the trash bin; Tool Hang, the frame
    assembled into the upright stand and the tool hanging on the frame.
    `info["is_success"]`.

    ## Info
    `is_success` (np.bool_), `eef_pos` (float64, m: the end-effector position, for the
    trajectory metrics; (3,), Transport (2, 3): arm 0's, then arm 1's), `sim_state`
    ((D,) float64: the flattened MuJoCo state ``[time, qpos, qvel]``; D = 32 Lift, 71 Can,
    45 Square, 115 Transport, 58 ToolHang), after `reset` and every `step`.

    ## Starting State
    robosuite's reset draw: the object(s) placed by the task's placement sampler and each arm
    at its home joint configuration plus Gaussian noise (std 0.02 rad). robosuite draws both
    from NumPy's global RNG, so `reset(seed=s)` runs robosuite's reset with the global RNG
    seeded with `s` and restores the global RNG afterwards: the same seed gives the same
    initial state and, under the same actions, the same trajectory, whatever ran before.
    `reset()` without a seed draws one from `self.np_random`. `options={"state": sim_state}`
    first resets (with `seed`, if given), then sets that flattened MuJoCo state (an
    `info["sim_state"]` of the same task). Seeds outside ``[0, 2**32)`` raise `ValueError`. The
    MJCF model is built once per env (`hard_reset=False`), under NumPy's global RNG seeded with
    `MODEL_BUILD_SEED`: the sizes robosuite draws at construction (Lift's cube) are the same in
    every env of a task, so a reset seed gives the same state in any process.

    ## Episode End
    ### Termination
    On success if `terminate_on_success` (the default); never otherwise. Stepping after
    termination or before the first reset raises `gymnasium.error.ResetNeeded`.
    ### Truncation
    Never by the env; `gym.make` adds `TimeLimit` at Diffusion Policy's `max_steps`: 400 for
    Lift, Can and Square, 700 for Transport and Tool Hang.

    ## Arguments
    | Parameter            | Type        | Default     | Description |
    |----------------------|-------------|-------------|-------------|
    | env_name             | str         | "Lift"      | robosuite env (see Description) |
    | render_mode          | str or None | None        | None or "rgb_array" |
    | render_size          | int         | 256         | side of the square rendered image (px) |
    | camera               | str         | "agentview" | camera that `render()` draws |
    | terminate_on_success | bool        | True        | end the episode at the first success |
    | action_mode          | str         | "delta"     | "delta" or "absolute" (see Action Space) |

    `robosuite_env` is the wrapped robosuite env (privileged access for experts and replay).

    ```python
    import gymnasium as gym
    env = gym.make("kan_policy.envs:KP/Can-v0", render_mode="rgb_array")
    abs_env = gym.make("kan_policy.envs:KP/CanAbs-v0")  # absolute target-pose actions
    ```

    ## Version History
    * v0: initial version (robosuite 1.5.1, BASIC composite controller, robomimic's low-dim keys).
      Transport and Tool Hang were added later as v0 too (new ids; Lift, Can and Square are
      unchanged). The absolute-action ids `KP/LiftAbs-v0`, `KP/CanAbs-v0` and
      `KP/SquareAbs-v0` (`action_mode="absolute"`) were added later as v0 too (new ids; the
      delta ids are unchanged). Fixed in v0 (2026-12-21): the model is built under
      `MODEL_BUILD_SEED`; before, Lift's cube size varied between env instances (not between
      resets), so a reset seed gave slightly different states in different processes.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": CONTROL_FREQ}

    def __init__(
        self,
        env_name: str = "Lift",
        render_mode: str | None = None,
        render_size: int = 256,
        camera: str = "agentview",
        terminate_on_success: bool = True,
        action_mode: str = DELTA,
    ) -> None:
        EzPickle.__init__(
            self, env_name, render_mode, render_size, camera, terminate_on_success, action_mode
        )
        self.task: RobomimicTask = _task(env_name, action_mode)
        self.action_mode = action_mode
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if isinstance(render_size, bool) or not isinstance(render_size, int) or render_size < 1:
            raise ValueError(f"render_size must be a positive int, got {render_size!r}")
        if not isinstance(terminate_on_success, bool):
            raise TypeError(
                f"terminate_on_success must be a bool, got {type(terminate_on_success).__name__}"
            )
        self.render_mode = render_mode
        self.render_size = render_size
        self.camera = camera
        self.terminate_on_success = terminate_on_success

        self.observation_space = spaces.Dict(
            {
                k: spaces.Box(-np.inf, np.inf, (d,), np.float64)
                for k, d in self.task.key_dims.items()
            }
        )
        with _global_numpy_seed(MODEL_BUILD_SEED):
            self.robosuite_env = make_robosuite_env(
                **robosuite_kwargs(
                    env_name, offscreen=render_mode is not None, action_mode=action_mode
                )
            )
        if camera not in self.robosuite_env.sim.model.camera_names:
            names = list(self.robosuite_env.sim.model.camera_names)
            self.robosuite_env.close()
            raise ValueError(f"camera must be one of {names}, got {camera!r}")
        if action_mode == ABSOLUTE:
            low, high = absolute_action_bounds(self.robosuite_env)
            self.action_space = spaces.Box(low.astype(np.float32), high.astype(np.float32))
        else:
            shape = (self.task.action_dim,)
            self.action_space = spaces.Box(NORMALISED_LOW, NORMALISED_HIGH, shape, np.float32)
        # the box the actions are clipped to, as float64 (robosuite's dtype)
        self._low = self.action_space.low.astype(np.float64)
        self._high = self.action_space.high.astype(np.float64)
        self._needs_reset = True

    # --- Gymnasium API ----------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Starts an episode (see the class docstring, Starting State).

        Args:
            seed: Reset seed in ``[0, 2**32)`` (else ValueError); also seeds `self.np_random`.
            options: Optional ``{"state": (D,) flattened MuJoCo state}``.

        Returns:
            ``(observation, info)``.
        """
        if seed is not None:
            check_seed_range(seed, name="reset seed")
        options = {} if options is None else options
        unknown = set(options) - {"state"}
        if unknown:
            raise ValueError(f"options: unknown keys {sorted(unknown)}; expected 'state'")
        state = None
        if "state" in options:
            state = finite_vector(options["state"], self.task.sim_state_dim, "options['state']")
        super().reset(seed=seed)
        draw = seed if seed is not None else int(self.np_random.integers(0, 2**32))
        with _global_numpy_seed(draw):
            self.robosuite_env.reset()
        if state is not None:
            raw = restore_state(self.robosuite_env, state)
        else:
            raw = sensed_observations(self.robosuite_env)
        self._needs_reset = False
        return self._observation(raw), self._info(raw)

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Runs one 0.05 s control step (25 physics substeps).

        Args:
            action: ``(7,)`` normalised OSC_POSE delta and gripper command per arm (``(14,)``
                for Transport, arm 0 first), clipped to [-1, 1]; with ``action_mode="absolute"``
                the target pose and gripper command, clipped to `action_space`.

        Returns:
            ``(observation, reward, terminated, truncated=False, info)``.
        """
        if self._needs_reset:
            raise ResetNeeded("RobomimicEnv.step called before reset() or after termination")
        action = finite_vector(action, self.task.action_dim, "action")
        command = np.clip(action, self._low, self._high)
        raw, reward, _, _ = self.robosuite_env.step(command)
        info = self._info(raw)
        terminated = bool(info["is_success"]) and self.terminate_on_success
        self._needs_reset = terminated
        return self._observation(raw), float(reward), terminated, False, info

    def render(self) -> np.ndarray | None:
        """Renders `camera` at ``render_size`` px.

        Returns:
            ``(render_size, render_size, 3)`` uint8 RGB image, or None if `render_mode` is None.
        """
        if self.render_mode is None:
            gym.logger.warn("RobomimicEnv.render called with render_mode=None; nothing is rendered")
            return None
        size = self.render_size
        image = self.robosuite_env.sim.render(width=size, height=size, camera_name=self.camera)
        return np.ascontiguousarray(image[::-1])  # OpenGL rows start at the bottom

    def close(self) -> None:
        """Frees the simulation and its renderer."""
        env = self.__dict__.pop("robosuite_env", None)
        if env is not None:
            env.close()

    # --- observation / info -----------------------------------------------------------------
    def _observation(self, raw: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        obs = {OBJECT_KEY: np.array(raw[ROBOSUITE_OBJECT_KEY], dtype=np.float64)}
        obs.update({k: np.array(raw[k], dtype=np.float64) for k in self.task.robot_keys})
        return obs

    def _info(self, raw: dict[str, np.ndarray]) -> dict[str, Any]:
        eef = np.array([raw[k] for k in self.task.eef_keys], dtype=np.float64)
        return {
            "is_success": np.bool_(self.robosuite_env._check_success()),
            "eef_pos": eef.reshape(eef_shape(self.task)),
            "sim_state": self.robosuite_env.sim.get_state().flatten(),
        }


def _task(env_name: str, action_mode: str = DELTA) -> RobomimicTask:
    if action_mode not in ACTION_MODES:
        raise ValueError(f"action_mode must be one of {list(ACTION_MODES)}, got {action_mode!r}")
    tasks = TASKS_BY_MODE[action_mode]
    if env_name not in tasks:
        raise ValueError(
            f"env_name must be one of {sorted(tasks)} with action_mode={action_mode!r}, "
            f"got {env_name!r}"
        )
    return tasks[env_name]
