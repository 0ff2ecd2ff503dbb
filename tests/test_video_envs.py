"""Every env family's evaluation envs render for videos (the runner's ``--video`` path)."""

from __future__ import annotations

import os

import pytest

import kan_policy.envs  # noqa: F401  (registers the tasks)
from kan_policy.agents.training.run_setup import make_eval_env_factory
from kan_policy.envs.task_registry import get_task, registered_tasks

os.environ.setdefault("MUJOCO_GL", "egl")

# One id per family keeps this cheap; the families share their env class and its arguments.
BUILT_IN = [i for i in registered_tasks() if i.startswith("KP/")]  # not tests' toy tasks
FIRST_OF_FAMILY = sorted({get_task(i).family: i for i in reversed(BUILT_IN)}.values())


@pytest.mark.parametrize("env_id", FIRST_OF_FAMILY)
def test_video_env_renders_frames(env_id):
    task = get_task(env_id)
    env = make_eval_env_factory(env_id, n_obs_steps=2, max_steps=3)(task.test_start_seed, 1, True)
    try:
        pixels = env.reset()["pixels"]
        assert pixels.dtype.is_floating_point is False and pixels.shape[-1] == 3
        assert pixels.shape[-3] >= 96 and pixels.shape[-2] >= 96  # watchable frames
        assert int(pixels.max()) > 0  # not a black frame
    finally:
        env.close()
