"""The scripted Tool Hang expert: valid actions on a short rollout; success under -m slow."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from kan_policy.envs import get_task
from kan_policy.envs.robomimic.tool_hang_expert import ToolHangExpert
from kan_policy.envs.task_registry import resolve

ENV_ID = "KP/ToolHang-v0"
#: Seeds on which the expert succeeded when measured (seeds 0-9: all ten).
SUCCESS_SEEDS = (0, 1, 2)


def test_registered_as_tool_hangs_ph_expert():
    task = get_task(ENV_ID)
    assert resolve(task.demos.expert) is ToolHangExpert
    assert not task.demos.scripted  # no mh expert
    # the scripted data imitates robomimic's ph, as robomimic's own file does
    assert task.paper_column("I") == task.paper_column("I", "robomimic") == "Tool hang (ph)"


def test_runs_and_gives_valid_actions():
    env = gym.make(ENV_ID)
    try:
        obs, _ = env.reset(seed=0)
        expert = ToolHangExpert(0)
        expert.reset(env)
        for _ in range(60):  # the approach, descent and grasp of the frame
            action = expert.act(obs, env)
            assert action.shape == (7,) and action.dtype == np.float32
            assert np.isfinite(action).all() and np.abs(action).max() <= 1.0
            obs, _, terminated, truncated, _ = env.step(action)
            assert not (terminated or truncated)
        assert expert._tracker is not None and expert._tracker.index >= 2
    finally:
        env.close()


def test_act_before_reset_raises():
    with pytest.raises(RuntimeError):
        ToolHangExpert(0).act({}, None)


@pytest.mark.slow  # up to 3 episodes of ~450-700 steps: ~10-30 s
def test_succeeds_on_a_measured_seed():
    env = gym.make(ENV_ID)
    try:
        for seed in SUCCESS_SEEDS:
            obs, _ = env.reset(seed=seed)
            expert = ToolHangExpert(seed)
            expert.reset(env)
            terminated = truncated = False
            while not (terminated or truncated):
                obs, _, terminated, truncated, info = env.step(expert.act(obs, env))
            if terminated and info["is_success"]:
                return
        pytest.fail(f"no success on seeds {SUCCESS_SEEDS}")
    finally:
        env.close()
