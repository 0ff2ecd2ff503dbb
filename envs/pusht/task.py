"""Push-T's task facts and its two registry entries (no simulator import: numpy only).

The env (`kan_policy.envs.pusht.env`), the expert and the importer read these constants; the
rest of the code reads the :class:`~kan_policy.envs.task_registry.TaskSpec` entries.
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

WORKSPACE_SIZE = 512  # px, side of the square arena
CONTROL_HZ = 10
SUCCESS_THRESHOLD = 0.95  # coverage above which an episode succeeds (DP's success_threshold)
MAX_EPISODE_STEPS = 300  # DP's max_steps: 30 s at 10 Hz
#: Diffusion Policy's Push-T test seeds: 100000..100049.
TEST_START_SEED, TEST_EPISODES = 100000, 50

STATE_ENV_ID = "KP/PushT-v0"
KEYPOINTS_ENV_ID = "KP/PushTKeypoints-v0"
N_BLOCK_KEYPOINTS = 9  # farthest-point keypoints on the T (the keypoint observation)
#: The paper's Push-T column: Table I's, and the one task of Tables II and III.
PAPER_COLUMN = "Push-T (ph)"


def coverage_array(coverage: np.ndarray) -> np.ndarray:
    """Validated per-step coverage ``(T,)`` in ``[0, 1]``."""
    array = np.asarray(coverage, dtype=np.float64)
    if array.ndim != 1 or array.size == 0:
        raise ValueError(f"coverage must have shape (T,) with T >= 1, got {array.shape}")
    if not np.all(np.isfinite(array)) or array.min() < 0 or array.max() > 1:
        raise ValueError("coverage values must be finite and within [0, 1]")
    return array


def episode_success(coverage: np.ndarray, threshold: float = SUCCESS_THRESHOLD) -> bool:
    """Push-T success: ``max_t coverage_t > threshold``.

    Args:
        coverage: Per-step goal coverage fractions, shape ``(T,)``, in ``[0, 1]``.
        threshold: Success threshold on coverage.

    Returns:
        Whether the episode succeeded.
    """
    return bool(coverage_array(coverage).max() > _positive("threshold", threshold))


def pusht_score(coverage: np.ndarray, threshold: float = SUCCESS_THRESHOLD) -> float:
    """Diffusion Policy's per-episode Push-T score ``max_t clip(coverage_t / threshold, 0, 1)``.

    Args:
        coverage: Per-step goal coverage fractions, shape ``(T,)``, in ``[0, 1]``.
        threshold: Coverage that earns full credit.

    Returns:
        Score in ``[0, 1]`` (dimensionless).
    """
    array = coverage_array(coverage)
    return float(np.clip(array / _positive("threshold", threshold), 0.0, 1.0).max())


def pusht_outcome(info: Mapping[str, np.ndarray]) -> EpisodeOutcome:
    """Outcome of a Push-T episode from its per-step ``coverage``."""
    coverage = coverage_array(info["coverage"])
    return EpisodeOutcome(
        success=episode_success(coverage),
        score=pusht_score(coverage),
        progress_max=float(coverage.max()),
    )


def goal_outline() -> np.ndarray:
    """The goal pose's T outline ``(8, 2)`` in world px."""
    from kan_policy.envs.pusht.env import GOAL_POSE, TEE_OUTLINE, tee_to_world  # pymunk: lazy

    return tee_to_world(TEE_OUTLINE, GOAL_POSE[:2], float(GOAL_POSE[2]))


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return value


_AGENT = LayoutField("agent_pos", 2, "px")
_COMMON = {
    "entry_point": "kan_policy.envs.pusht.env:PushTEnv",
    "family": "pusht",
    "control_dt": 1.0 / CONTROL_HZ,
    "max_episode_steps": MAX_EPISODE_STEPS,
    "test_start_seed": TEST_START_SEED,
    "test_episodes": TEST_EPISODES,
    "action": (LayoutField("target_pos", 2, "px"),),
    "info_fields": (
        InfoField("coverage", (), "float64"),
        InfoField("is_success", (), "bool"),
        InfoField("agent_pos", (2,), "float64", "px"),
        InfoField("block_pose", (3,), "float64", "px, px, rad"),
    ),
    "state_keys": ("agent_pos", "block_pose"),
    "demo_info_keys": ("coverage", "is_success", "agent_pos"),
    "outcome": pusht_outcome,
    "end_effector_key": "agent_pos",
    "length_unit": "px",
    # v_eps 2 px/s (gamma = 8 px^3/s^3); the gate 10 px/s drops the pusher's resting samples.
    "video_kwargs": {"render_size": 256},  # px, square frames (the env's default 96 is tiny)
    "speed_epsilon": 2.0,
    "min_speed": 10.0,
    "demos": DemoSource(
        expert="kan_policy.envs.pusht.expert:PushTExpert",
        importers={
            "human": "Import Diffusion Policy's pusht_cchi_v7_replay.zarr with "
            "kan_policy.envs.pusht.dp_zarr.import_pusht_zarr(zarr_path, env_id=..., root=...)."
        },
    ),
    "plot": PlotSpec(
        extent=(0.0, float(WORKSPACE_SIZE), 0.0, float(WORKSPACE_SIZE)),
        goal=goal_outline,
        invert_y=True,  # image coordinates (y down), as its renders
    ),
    "paper_columns": {"I": PAPER_COLUMN, "II": PAPER_COLUMN, "III": PAPER_COLUMN},
    # Measured at the cpu budget (KP-C, seed 0, 4k steps, validation seeds; README, Results):
    # the cosine decay anneals before the model has learned enough (constant lr after the
    # warm-up: 26 % / 0.760, cosine 16 % / 0.708), and predicting 8 steps instead of Diffusion
    # Policy's 16 learns faster still (40 % / 0.856), and batches of 512 windows instead of 256
    # learn as much per window (58 % / 0.922 at 4k steps; 256 x 8k: 60 % / 0.907) in ~10 % less
    # training time. Other tasks keep DP's values.
    "training_defaults": {
        "optim.schedule": "constant",
        "policy.horizon": 8,
        "train.batch_size": 512,
    },
}

STATE_TASK = register_task(
    TaskSpec(
        env_id=STATE_ENV_ID,
        kwargs={"obs_type": "state"},
        dataset_name="pusht",
        observation=(
            _AGENT,
            LayoutField("block_pos", 2, "px"),
            LayoutField("block_angle", 1, "rad"),
        ),
        **_COMMON,
    )
)
KEYPOINTS_TASK = register_task(
    TaskSpec(
        env_id=KEYPOINTS_ENV_ID,
        kwargs={"obs_type": "keypoints"},
        dataset_name="pusht_keypoints",
        observation=(LayoutField("block_keypoints", 2 * N_BLOCK_KEYPOINTS, "px"), _AGENT),
        **_COMMON,
    ),
    default=True,  # the recipes' task: Diffusion Policy's low-dim Push-T observation
)
