"""Franka Kitchen (gymnasium-robotics ``FrankaKitchen-v1``) with D4RL's 60-D observation."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import EzPickle
from gymnasium_robotics.envs.franka_kitchen.franka_env import DEFAULT_CAMERA_CONFIG
from gymnasium_robotics.envs.franka_kitchen.kitchen_env import (
    BONUS_THRESH,
    OBS_ELEMENT_GOALS,
    OBS_ELEMENT_INDICES,
)
from gymnasium_robotics.envs.franka_kitchen.kitchen_env import KitchenEnv as _RoboticsKitchen

from kan_policy.envs.kitchen.task import (
    CONTROL_DT,
    OBJECT_QPOS_DIM,
    QPOS_DIM,
    ROBOT_QPOS_DIM,
    SUBTASKS,
    TERMINATE_AFTER,
    check_subtasks,
)
from kan_policy.envs.seeding import check_seed_range

ROBOT_NOISE_RATIO = 0.1  # Diffusion Policy's kitchen env (gymnasium-robotics' default is 0.01)
OBJECT_NOISE_RATIO = 0.0005  # gymnasium-robotics' and D4RL's default
EEF_SITE = "end_effector"
OBS_TYPES = ("d4rl", "dict")


def subtask_distance(qpos: np.ndarray, subtask: str) -> np.ndarray:
    """``|qpos[OBS_ELEMENT_INDICES[subtask]] - OBS_ELEMENT_GOALS[subtask]|_2`` (qpos units).

    Args:
        qpos: ``(..., 30)`` simulator qpos (or the first 30 entries of a D4RL observation).
        subtask: One of `SUBTASKS`.
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    error = qpos[..., OBS_ELEMENT_INDICES[subtask]] - OBS_ELEMENT_GOALS[subtask]
    return np.linalg.norm(error, axis=-1)


def subtasks_done(qpos: np.ndarray) -> np.ndarray:
    """Which subtasks lie within ``BONUS_THRESH`` of their goal: ``(..., 7)`` bool (`SUBTASKS`)."""
    return np.stack([subtask_distance(qpos, s) < BONUS_THRESH for s in SUBTASKS], axis=-1)


def completions(qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The env's ``completed`` and ``completion_rank`` after each step of one episode.

    Args:
        qpos: ``(T, 30)`` simulator qpos after each step (or the first 30 observation entries).

    Returns:
        ``(T, 7)`` bool, subtasks done at or before each step (sticky), and ``(T, 7)`` int64
        ranks: 1 for the first completed, 2 for the second, ... (shared within a step), 0 if not
        yet. All 7 subtasks count (the env counts only its active ones).
    """
    done = np.logical_or.accumulate(subtasks_done(qpos), axis=0)
    first = np.where(done.any(0), done.argmax(0), -1)  # the step each subtask completed at
    order = {step: k + 1 for k, step in enumerate(np.unique(first[first >= 0]))}
    rank_when_done = np.array([order.get(step, 0) for step in first], dtype=np.int64)
    return done, np.where(done, rank_when_done[None, :], 0).astype(np.int64)


def d4rl_goal(subtasks: tuple[str, ...] = SUBTASKS) -> np.ndarray:
    """D4RL's goal block ``(30,)``: each active subtask's goal at its qpos indices, 0 elsewhere."""
    goal = np.zeros(QPOS_DIM)
    for name in check_subtasks(subtasks):
        goal[OBS_ELEMENT_INDICES[name]] = OBS_ELEMENT_GOALS[name]
    return goal


class KitchenEnv(gym.Env, EzPickle):
    r"""Franka Kitchen: complete any 5 of 7 kitchen subtasks with a 9-DoF Franka arm.

    ## Description
    gymnasium-robotics 1.4.2 ``FrankaKitchen-v1`` (the relay-policy-learning / D4RL kitchen on
    the MuJoCo bindings) with all 7 objects active, as Diffusion Policy's ``KitchenAllV0``: an
    episode counts every subtask completed, in any order. A subtask is complete once its
    simulator qpos lies within ``BONUS_THRESH`` = 0.3 (Euclidean norm, qpos units) of its goal;
    it stays complete (D4RL removes completed tasks). Control period 0.08 s (12.5 Hz: 40 MuJoCo
    steps of 0.002 s).

    | Subtask       | qpos   | Goal                                     | Passes at about      |
    |---------------|--------|------------------------------------------|----------------------|
    | bottom burner | 11, 12 | -0.88, -0.01                             | knob 2 <= -0.6 rad   |
    | top burner    | 15, 16 | -0.92, -0.01                             | knob 4 <= -0.6 rad   |
    | light switch  | 17, 18 | -0.69, -0.05                             | switch <= -0.39 rad  |
    | slide cabinet | 19     | 0.37                                     | slide >= 0.07 m      |
    | hinge cabinet | 20, 21 | 0.0, 1.45                                | right door >= 1.15 rad |
    | microwave     | 22     | -0.75                                    | door <= -0.45 rad    |
    | kettle        | 23-29  | -0.23, 0.75, 1.62, 0.99, 0.0, 0.0, -0.06 | on the top left burner |

    ## Action Space
    `Box(-1.0, 1.0, (9,), float32)`: joint velocities in units of 2 rad/s (fingers 2 m/s), as
    gymnasium-robotics: the position actuators get ``ctrl = q_obs + 2 a dt`` with ``q_obs`` the
    *observed* (noisy) robot qpos, clipped to the joint velocity (±10) and position limits.
    Values outside [-1, 1] (however large) are clipped to it; NaN/inf or a shape other than
    (9,) raises `ValueError`.

    | Num | Action                            | Min | Max | Type (Unit) |
    |-----|-----------------------------------|-----|-----|-------------|
    | 0-6 | arm joint 1-7 velocity            | -1  | 1   | velocity (2 rad/s) |
    | 7-8 | finger joint 1-2 velocity         | -1  | 1   | velocity (2 m/s) |

    ## Observation Space
    `obs_type="d4rl"` (`KP/Kitchen-v0`): `Box(-inf, inf, (60,), float64)`, D4RL's kitchen
    observation that Diffusion Policy's low-dim kitchen policies use: the simulator qpos (robot
    9, objects 21) with observation noise, then the goal in qpos index space.

    | Num   | Observation                                        | Source        | Unit |
    |-------|----------------------------------------------------|---------------|------|
    | 0-6   | robot:panda0_joint1-7 angle                        | qpos[0:7]     | rad |
    | 7-8   | robot:panda0_finger_joint1-2 position              | qpos[7:9]     | m |
    | 9-10  | knob_Joint_1, bottom_right_burner                  | qpos[9:11]    | rad, m |
    | 11-12 | knob_Joint_2, bottom_left_burner (bottom burner)   | qpos[11:13]   | rad, m |
    | 13-14 | knob_Joint_3, top_right_burner                     | qpos[13:15]   | rad, m |
    | 15-16 | knob_Joint_4, top_left_burner (top burner)         | qpos[15:17]   | rad, m |
    | 17-18 | light_switch, light_joint (light switch)           | qpos[17:19]   | rad, m |
    | 19    | slide_cabinet (slide cabinet)                      | qpos[19:20]   | m |
    | 20-21 | left_hinge_cabinet, right_hinge_cabinet            | qpos[20:22]   | rad |
    | 22    | microwave (door)                                   | qpos[22:23]   | rad |
    | 23-25 | kettle position x, y, z                            | qpos[23:26]   | m |
    | 26-29 | kettle orientation quaternion w, x, y, z           | qpos[26:30]   | 1 |
    | 30-59 | goal of qpos[i] at 30 + i (subtask table), else 0  | goal[0:30]    | qpos units |

    Noise, drawn from the episode's generator at every observation: robot entries
    ``+ robot_noise_ratio * 0.1 * U(-1, 1)`` (default 0.1, Diffusion Policy's setting), object
    entries ``+ object_noise_ratio * amp * U(-1, 1)`` with gymnasium-robotics' amplitudes
    ``amp`` (0.0005-0.1; default ratio 0.0005). The goal block is exact.
    `obs_type="dict"`: gymnasium-robotics' native dict (``observation`` (59,): robot qpos 9,
    robot qvel 9, object qpos 21, object qvel 20, with the same noise; ``achieved_goal`` and
    ``desired_goal``: per active subtask its exact qpos and goal). Only the 60-D observation
    matches the task registry's layout (datasets, policies).

    ## Rewards
    The number of subtasks completed in this step (D4RL's sparse reward).

    ## Success Criteria
    At least ``terminate_after`` (default 5) subtasks completed: `info["is_success"]`.
    The registry's episode score is the most subtasks completed / 7.

    ## Info
    `is_success` (np.bool_), `num_completed` (np.int64: the task score, subtasks completed so
    far), `completed` ((7,) bool, subtask table order), `completion_rank` ((7,) int64: 1 for
    the first subtask completed, 2 for the second, ..., 0 if not yet; subtasks completed in the
    same step share a rank), `completed_tasks` (tuple of names in completion order), `eef_pos`
    ((3,) float64 m: the ``end_effector`` site), `qpos` ((30,) float64) and `qvel` ((29,)
    float64): the exact MuJoCo state (for replay and the scripted expert).

    ## Starting State
    gymnasium-robotics' fixed start (arm above the counter, doors closed, burners and light
    off, kettle on the bottom left burner), identical for every seed. `reset(seed=s)` seeds the
    episode's generator, which draws the observation noise (and through the noisy qpos, the
    control offsets); `reset()` without a seed draws the next episode seed from the previous
    one. Seeds outside ``[0, 2**32)`` raise `ValueError`.

    ## Episode End
    ### Termination
    When ``terminate_after`` subtasks are complete. Stepping after termination or before the
    first reset raises `gymnasium.error.ResetNeeded`.
    ### Truncation
    Never by the env; `gym.make` adds `TimeLimit(280)` (Diffusion Policy's kitchen
    ``max_steps``).

    ## Arguments
    | Parameter          | Type          | Default   | Description |
    |--------------------|---------------|-----------|-------------|
    | obs_type           | str           | "d4rl"    | "d4rl" (60-D) or "dict" (native) |
    | subtasks           | tuple of str  | SUBTASKS  | the active subtasks (table names) |
    | terminate_after    | int           | 5         | completions that end an episode |
    | robot_noise_ratio  | float         | 0.1       | scale of the robot observation noise |
    | object_noise_ratio | float         | 0.0005    | scale of the object observation noise |
    | render_mode        | str or None   | None      | None or "rgb_array" |
    | render_size        | tuple of int  | (240, 320) | rendered (height, width) in px |

    Rendering (headless: ``MUJOCO_GL=egl``, which `kan_policy.envs.kitchen` sets unless it is
    set) uses its own `mujoco.Renderer` with shadows off and an offscreen buffer of the frame
    size (gymnasium-robotics' renderer asks for 2560 x 1920 px with 4 shadow-casting lights and
    runs below 1 frame/s on a CPU).

    ```python
    import gymnasium as gym
    env = gym.make("kan_policy.envs:KP/Kitchen-v0", render_mode="rgb_array")
    ```

    ## Version History
    * v0: initial version (gymnasium-robotics 1.4.2 ``FrankaKitchen-v1``, MuJoCo 3.3.7-3.9).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array"],
        "render_fps": 1.0 / CONTROL_DT,
    }

    def __init__(
        self,
        obs_type: str = "d4rl",
        subtasks: tuple[str, ...] = SUBTASKS,
        terminate_after: int = TERMINATE_AFTER,
        robot_noise_ratio: float = ROBOT_NOISE_RATIO,
        object_noise_ratio: float = OBJECT_NOISE_RATIO,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (240, 320),
    ) -> None:
        EzPickle.__init__(
            self,
            obs_type,
            subtasks,
            terminate_after,
            robot_noise_ratio,
            object_noise_ratio,
            render_mode,
            render_size,
        )
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {list(OBS_TYPES)}, got {obs_type!r}")
        self.subtasks = check_subtasks(subtasks)
        if not self.subtasks:
            raise ValueError(f"subtasks must name at least one of {list(SUBTASKS)}")
        if (
            isinstance(terminate_after, bool)
            or not isinstance(terminate_after, int)
            or not 1 <= terminate_after <= len(self.subtasks)
        ):
            raise ValueError(
                f"terminate_after must be an int in 1..{len(self.subtasks)} (the number of "
                f"active subtasks), got {terminate_after!r}"
            )
        for name, value in (
            ("robot_noise_ratio", robot_noise_ratio),
            ("object_noise_ratio", object_noise_ratio),
        ):
            if not (isinstance(value, int | float) and np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite float >= 0, got {value!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        size = tuple(render_size)
        if len(size) != 2 or not all(isinstance(v, int) and v >= 1 for v in size):
            raise ValueError(
                f"render_size must be (height, width) positive ints, got {render_size!r}"
            )
        self.obs_type = obs_type
        self.terminate_after = terminate_after
        self.render_mode = render_mode
        self.render_size = size

        self.sim = _RoboticsKitchen(
            tasks_to_complete=list(self.subtasks),
            terminate_on_tasks_completed=False,
            object_noise_ratio=float(object_noise_ratio),
            robot_noise_ratio=float(robot_noise_ratio),
        )
        self.model, self.data = self.sim.model, self.sim.data
        self._eef_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, EEF_SITE)
        self._goal = d4rl_goal(self.subtasks)
        self._active = np.array([s in self.subtasks for s in SUBTASKS])
        self.action_space = spaces.Box(-1.0, 1.0, shape=(ROBOT_QPOS_DIM,), dtype=np.float32)
        if obs_type == "d4rl":
            self.observation_space = spaces.Box(-np.inf, np.inf, (2 * QPOS_DIM,), np.float64)
        else:
            self.observation_space = self.sim.observation_space
        self._rank = np.zeros(len(SUBTASKS), dtype=np.int64)
        self._order: list[str] = []
        self._needs_reset = True
        self._renderer: mujoco.Renderer | None = None

    # --- observation and info ---------------------------------------------------------------
    def _observation(self, native: dict[str, Any]) -> Any:
        flat = native["observation"]
        if self.obs_type == "dict":
            return {
                "observation": flat.copy(),
                "achieved_goal": {k: v.copy() for k, v in native["achieved_goal"].items()},
                "desired_goal": {k: v.copy() for k, v in native["desired_goal"].items()},
            }
        robot_qpos = flat[:ROBOT_QPOS_DIM]
        object_qpos = flat[2 * ROBOT_QPOS_DIM : 2 * ROBOT_QPOS_DIM + OBJECT_QPOS_DIM]
        return np.concatenate([robot_qpos, object_qpos, self._goal])

    def _update_completions(self) -> int:
        """Marks newly completed subtasks; returns how many completed in this step."""
        new = subtasks_done(self.data.qpos) & self._active & (self._rank == 0)
        if new.any():
            self._rank[new] = self._rank.max() + 1
            self._order += [s for s, n in zip(SUBTASKS, new) if n]
        return int(new.sum())

    def _info(self) -> dict[str, Any]:
        mujoco.mj_kinematics(self.model, self.data)  # site positions of the current qpos
        completed = self._rank > 0
        return {
            "is_success": np.bool_(completed.sum() >= self.terminate_after),
            "num_completed": np.int64(completed.sum()),
            "completed": completed,
            "completion_rank": self._rank.copy(),
            "completed_tasks": tuple(self._order),
            "eef_pos": self.data.site_xpos[self._eef_site].copy(),
            "qpos": self.data.qpos.copy(),
            "qvel": self.data.qvel.copy(),
        }

    # --- Gymnasium API ----------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Resets to the fixed start; ``seed`` seeds the observation noise (see the spec)."""
        if seed is not None:
            check_seed_range(seed)
        super().reset(seed=seed)
        native, _ = self.sim.reset(seed=int(self.np_random.integers(2**32)))
        self._rank[:] = 0
        self._order = []
        self._needs_reset = False
        return self._observation(native), self._info()

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """One 0.08 s control step with a ``(9,)`` joint-velocity action (see the spec)."""
        if self._needs_reset:
            raise ResetNeeded("KitchenEnv.step called before reset() or after termination")
        try:
            action = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"action must be a (9,) array of joint velocities: {err}") from None
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"action must have shape {self.action_space.shape} (7 arm + 2 finger joint "
                f"velocities in units of 2 rad/s), got {action.shape}"
            )
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action}")
        native, _, _, _, _ = self.sim.step(np.clip(action, -1.0, 1.0))
        reward = float(self._update_completions())
        info = self._info()
        terminated = bool(info["is_success"])
        self._needs_reset = terminated
        return self._observation(native), reward, terminated, False, info

    def render(self) -> np.ndarray | None:
        """An RGB frame ``(height, width, 3)`` uint8 (gymnasium-robotics' camera, no shadows)."""
        if self.render_mode is None:
            gym.logger.warn("KitchenEnv.render called with render_mode=None; nothing is rendered")
            return None
        if self._renderer is None:
            height, width = self.render_size
            # The model asks for a 2560 x 1920 px buffer; one of the frame size renders faster.
            self.model.vis.global_.offheight, self.model.vis.global_.offwidth = height, width
            self._renderer = mujoco.Renderer(self.model, height=height, width=width)
            self._camera = mujoco.MjvCamera()
            for key, value in DEFAULT_CAMERA_CONFIG.items():
                if key == "lookat":
                    self._camera.lookat[:] = value
                else:
                    setattr(self._camera, key, value)
        mujoco.mj_kinematics(self.model, self.data)  # poses only: the dynamics state is untouched
        mujoco.mj_camlight(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self._camera)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        return self._renderer.render()

    def close(self) -> None:
        """Frees the renderer and the simulation."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.sim.close()
