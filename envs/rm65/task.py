"""The RM65 tasks' facts and registry entries (no simulator import: numpy only).

The paper's real-world tasks (Table IV) on a simulated RealMan RM65-6F: Push Cup, Sort and Give.
Evaluation set sizes are the paper's (Push Cup 90 tests, Sort 40, Give 20); episode caps are ours
(the paper reports mean execution times of 10-18 s and no cap).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from kan_policy.envs.task_registry import (
    DemoSource,
    EpisodeOutcome,
    InfoField,
    LayoutField,
    PlotSpec,
    TaskSpec,
    register_task,
)

PUSH_CUP_ENV_ID = "KP/RM65PushCup-v0"
PUSH_CUP_CONTROL_HZ = 10
PUSH_CUP_MAX_STEPS = 300  # 30 s
PUSH_CUP_TEST_EPISODES = 90  # the paper: 30 tests from each of the three start directions
#: Start directions of the cup relative to the target; reset(seed=s) uses s % 3.
PUSH_CUP_DIRECTIONS = ("left", "right", "front")
TEST_START_SEED = 100000


def success_outcome(info: Mapping[str, np.ndarray]) -> EpisodeOutcome:
    """Outcome from the per-step ``is_success`` flags: success and score 1 if any step succeeded."""
    success = bool(np.any(info["is_success"]))
    return EpisodeOutcome(success=success, score=float(success))


_PROPRIOCEPTION = (
    LayoutField("joint_pos", 6, "rad"),
    LayoutField("tcp_pos", 3, "m"),
    LayoutField("tcp_quat", 4, "1"),
    LayoutField("gripper_width", 1, "m"),
)
_ACTION = (
    LayoutField("tcp_translation", 3, "m"),
    LayoutField("tcp_rotation", 3, "rad"),
    LayoutField("gripper", 1, "1"),
)
_ARM_INFO = (
    InfoField("tcp_pos", (3,), "float64", "m"),
    InfoField("is_success", (), "bool"),
    InfoField("action_clipped", (), "bool"),
)
_COMMON = {
    "family": "rm65",
    "test_start_seed": TEST_START_SEED,
    "action": _ACTION,
    "end_effector_key": "tcp_pos",
    "length_unit": "m",
    # v_eps 2 mm/s regularises the curvature; the gate 1 cm/s drops the arm's resting samples.
    "speed_epsilon": 0.002,
    "min_speed": 0.01,
    "plot": PlotSpec(extent=(0.1, 0.7, -0.35, 0.35)),
}

PUSH_CUP_TASK = register_task(
    TaskSpec(
        env_id=PUSH_CUP_ENV_ID,
        entry_point="kan_policy.envs.rm65.push_cup:RM65PushCupEnv",
        dataset_name="rm65_push_cup",
        control_dt=1.0 / PUSH_CUP_CONTROL_HZ,
        max_episode_steps=PUSH_CUP_MAX_STEPS,
        test_episodes=PUSH_CUP_TEST_EPISODES,
        observation=(
            *_PROPRIOCEPTION,
            LayoutField("cup_pos", 3, "m"),
            LayoutField("cup_quat", 4, "1"),
            LayoutField("target_pos", 2, "m"),
        ),
        info_fields=(
            *_ARM_INFO,
            InfoField("cup_pos", (3,), "float64", "m"),
            InfoField("failed", (), "bool"),
            InfoField("start_direction", (), "int64"),
        ),
        state_keys=("tcp_pos", "cup_pos"),
        outcome=success_outcome,
        demos=DemoSource(expert="kan_policy.envs.rm65.experts:PushCupExpert"),
        **_COMMON,
    )
)
