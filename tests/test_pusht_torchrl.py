"""Tests of the TorchRL factory `make_env` for the Push-T ids."""

import numpy as np
import pytest
import torch
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from kan_policy.envs import make_env
from kan_policy.envs.torchrl_env import OBS_HISTORY_KEY

INFO_KEYS = ("coverage", "is_success", "agent_pos", "block_pose")


def dp_agent_start(seed):
    rs = np.random.RandomState(seed)
    return [rs.randint(50, 450), rs.randint(50, 450)]


def test_make_env_is_reachable_lazily_from_the_package():
    import kan_policy.envs
    from kan_policy.envs import torchrl_env

    assert kan_policy.envs.make_env is torchrl_env.make_env


def test_check_env_specs_single():
    check_env_specs(make_env("KP/PushT-v0", seed=0, n_obs_steps=2))


def test_check_env_specs_batched():
    env = make_env("KP/PushTKeypoints-v0", num_envs=2, seed=0, n_obs_steps=2)
    assert isinstance(env, SerialEnv) and env.batch_size == torch.Size([2])
    check_env_specs(env)


def test_rollout_records_info_and_history():
    env = make_env("KP/PushT-v0", seed=100000, n_obs_steps=3)
    td = env.rollout(6)
    for key in INFO_KEYS:
        assert ("next", key) in td.keys(True)
    assert td["next", "coverage"].shape == (6,) and td["next", "coverage"].dtype == torch.float64
    assert td["next", "is_success"].dtype == torch.bool
    assert td["observation"].dtype == torch.float32
    np.testing.assert_allclose(
        td["next", "agent_pos"].numpy(), td["next", "observation"][:, :2].numpy(), atol=1e-4
    )
    hist = td[OBS_HISTORY_KEY]
    assert hist.shape == (6, 3, 5)
    assert torch.equal(hist[0, 0], hist[0, 2])  # padding="same" repeats the first frame
    assert torch.equal(hist[:, -1], td["observation"])
    assert torch.equal(hist[2, 0], td["observation"][0])  # oldest frame of step 2 is step 0
    assert torch.equal(td["next", "episode_reward"][-1], td["next", "reward"].sum(0))


def test_batch_seeds_are_seed_plus_index():
    env = make_env("KP/PushT-v0", num_envs=3, seed=100000)
    td = env.reset()
    for i in range(3):
        np.testing.assert_array_equal(td["observation"][i, :2].numpy(), dp_agent_start(100000 + i))


def test_single_env_seed_and_later_episodes_are_deterministic():
    def starts(env):
        first = env.reset()["observation"].clone()
        second = env.reset()["observation"].clone()
        return first, second

    a_first, a_second = starts(make_env("KP/PushT-v0", seed=100007))
    b_first, b_second = starts(make_env("KP/PushT-v0", seed=100007))
    np.testing.assert_array_equal(a_first[:2].numpy(), dp_agent_start(100007))
    assert torch.equal(a_first, b_first) and torch.equal(a_second, b_second)
    assert not torch.equal(a_first, a_second)


def test_max_steps_truncates_and_rollout_continues():
    env = make_env("KP/PushT-v0", num_envs=2, seed=0, max_steps=4)
    td = env.rollout(10, break_when_any_done=False)
    assert td["next", "step_count"][0, :, 0].tolist() == [1, 2, 3, 4, 1, 2, 3, 4, 1, 2]
    assert (
        td["next", "truncated"][0, :, 0].tolist()
        == [False] * 3 + [True] + [False] * 3 + [True] + [False] * 2
    )


def test_render_adds_pixels():
    env = make_env("KP/PushT-v0", seed=0, render=True, render_size=32)
    td = env.rollout(2)
    assert td["pixels"].shape == (2, 32, 32, 3) and td["pixels"].dtype == torch.uint8


@pytest.mark.parametrize(
    "kwargs",
    [
        {"env_id": "PushT-v0"},
        {"num_envs": 0},
        {"n_obs_steps": 0},
        {"max_steps": 1.5},
        {"seed": -1},
        {"parallel": True},
    ],
)
def test_bad_arguments_raise(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        make_env(**{"env_id": "KP/PushT-v0", **kwargs})


@pytest.mark.slow
def test_parallel_env_specs_and_seeds():
    env = make_env("KP/PushT-v0", num_envs=2, parallel=True, seed=100000, n_obs_steps=2)
    try:
        assert isinstance(env, ParallelEnv)
        check_env_specs(env)
        env2 = make_env("KP/PushT-v0", num_envs=2, parallel=True, seed=100000)
        td = env2.reset()
        for i in range(2):
            np.testing.assert_array_equal(
                td["observation"][i, :2].numpy(), dp_agent_start(100000 + i)
            )
        env2.close()
    finally:
        env.close()
