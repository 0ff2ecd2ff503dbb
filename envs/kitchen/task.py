"""Franka Kitchen's task facts and its registry entry (no simulator import: numpy only).

The env (`kan_policy.envs.kitchen.env`), the expert and the data-format converters read these
constants; the rest of the code reads the :class:`~kan_policy.envs.task_registry.TaskSpec` entry.
The subtask goals, qpos indices and completion threshold are gymnasium-robotics' own
(``OBS_ELEMENT_GOALS``, ``OBS_ELEMENT_INDICES``, ``BONUS_THRESH``), read by the env.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from kan_policy.envs.task_registry import (
    DemoSource,
    EpisodeOutcome,
    InfoField,
    LayoutField,
    TaskSpec,
    register_task,
)

ENV_ID = "KP/Kitchen-v0"
#: The 7 subtasks in D4RL's ``ALL_TASKS`` order: the order of every per-subtask info vector.
SUBTASKS = (
    "bottom burner",
    "top burner",
    "light switch",
    "slide cabinet",
    "hinge cabinet",
    "microwave",
    "kettle",
)
TERMINATE_AFTER = 5  # completed subtasks that end an episode (the paper's Succ-5)
#: The subtasks the scripted expert has plans for (not yet: hinge cabinet, kettle).
EXPERT_SUBTASKS = ("bottom burner", "top burner", "light switch", "slide cabinet", "microwave")
MAX_EPISODE_STEPS = 280  # Diffusion Policy's kitchen max_steps: 22.4 s at 12.5 Hz
CONTROL_DT = 0.08  # s: frame_skip 40 x MuJoCo timestep 0.002 s
#: Diffusion Policy's kitchen test seeds 100000..100049 (they draw the observation noise).
TEST_START_SEED, TEST_EPISODES = 100000, 50
ROBOT_QPOS_DIM, OBJECT_QPOS_DIM = 9, 21
QPOS_DIM = ROBOT_QPOS_DIM + OBJECT_QPOS_DIM  # the goal block lives in this index space
QVEL_DIM = 29


def check_subtasks(names: Iterable[str], what: str = "subtasks") -> tuple[str, ...]:
    """Validated subtask names (no repeats), in the given order.

    Raises:
        ValueError: An unknown or repeated name (the message lists the valid ones).
    """
    if isinstance(names, str):
        raise ValueError(f"{what} must be a sequence of subtask names, got the str {names!r}")
    names = tuple(names)
    unknown = [n for n in names if n not in SUBTASKS]
    if unknown:
        raise ValueError(f"{what}: unknown subtask(s) {unknown}; valid: {list(SUBTASKS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"{what} repeat a subtask: {list(names)}")
    return names


def kitchen_outcome(info: Mapping[str, np.ndarray]) -> EpisodeOutcome:
    """Outcome of a kitchen episode from ``is_success`` and ``num_completed``, ``(T,)`` each.

    Success as the env reports it; ``stages_completed`` = the most subtasks completed at any
    step (0..7), score = that / 7.
    """
    completed = int(np.asarray(info["num_completed"]).max(initial=0))
    return EpisodeOutcome(
        success=bool(np.asarray(info["is_success"]).any()),
        score=completed / len(SUBTASKS),
        stages_completed=completed,
    )


TASK = register_task(
    TaskSpec(
        env_id=ENV_ID,
        entry_point="kan_policy.envs.kitchen.env:KitchenEnv",
        family="kitchen",
        dataset_name="kitchen",
        control_dt=CONTROL_DT,
        max_episode_steps=MAX_EPISODE_STEPS,
        test_start_seed=TEST_START_SEED,
        test_episodes=TEST_EPISODES,
        observation=(
            LayoutField("robot_qpos", ROBOT_QPOS_DIM, "rad (arm), m (fingers)"),
            LayoutField("object_qpos", OBJECT_QPOS_DIM, "rad, m, kettle pose (m, quaternion)"),
            LayoutField("goal", QPOS_DIM, "qpos units"),
        ),
        action=(LayoutField("joint_velocity", ROBOT_QPOS_DIM, "2 rad/s (fingers 2 m/s)"),),
        info_fields=(
            InfoField("is_success", (), "bool"),
            InfoField("num_completed", (), "int64"),
            InfoField("completed", (len(SUBTASKS),), "bool"),
            InfoField("completion_rank", (len(SUBTASKS),), "int64"),
            InfoField("eef_pos", (3,), "float64", "m"),
            InfoField("qpos", (QPOS_DIM,), "float64", "rad, m"),
            InfoField("qvel", (QVEL_DIM,), "float64", "rad/s, m/s"),
        ),
        state_keys=("qpos", "qvel"),
        demo_info_keys=("is_success", "num_completed", "completed", "completion_rank", "eef_pos"),
        outcome=kitchen_outcome,
        end_effector_key="eef_pos",
        length_unit="m",
        # v_eps 5 mm/s; the gate 2 cm/s drops the arm's resting samples between subtasks.
        speed_epsilon=0.005,
        min_speed=0.02,
        # The expert does as many subtasks as end an evaluation episode (the human
        # demonstrations do 4); the collection env ends there.
        demos=DemoSource(
            expert="kan_policy.envs.kitchen.expert:KitchenExpert",
            importers={
                "human": "Import Diffusion Policy's kitchen arrays with kan_policy.envs.kitchen."
                "formats.import_dp_kitchen(folder, root=...), a D4RL HDF5 file with "
                "import_d4rl_hdf5(file, root=...) or a local Minari dataset with "
                "kan_policy.envs.kitchen.minari_format.import_minari(dataset_id, root=...)."
            },
            env_kwargs={"terminate_after": TERMINATE_AFTER},
        ),
        # Diffusion Policy's low-dim kitchen runs execute 8 of 16 actions on D4RL's 566 demos.
        training_defaults={"policy.n_action_steps": 8, "data.episodes": 566},
        stage_count=len(SUBTASKS),
        # The paper's Table I: Succ-1 .. Succ-5 (an episode ends after 5 subtasks).
        success_levels=tuple(range(1, TERMINATE_AFTER + 1)),
        paper_columns={"I": "Kitchen (ph)"},
    )
)
