"""DiffusionPolicy, its TensorDict actor, chunked execution in TorchRL envs, snapshots, rollouts."""

import copy
import dataclasses
import math
import re

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tiny_training import (
    ACTION_DIM,
    HORIZON,
    N_ACTION_STEPS,
    N_OBS_STEPS,
    OBS_DIM,
    tiny_policy_config,
)

import kan_policy.envs
from kan_policy.agents.chunked_actor import make_chunked_policy, make_policy_actor
from kan_policy.agents.diffusion_policy import DiffusionPolicy
from kan_policy.agents.evaluation.rollout import EpisodeLabels, evaluate_policy
from kan_policy.agents.policy_checkpoint import (
    load_policy_snapshot,
    read_snapshot_metadata,
    save_policy_snapshot,
)
from kan_policy.agents.policy_config import DiffusionPolicyConfig
from kan_policy.envs import get_task
from kan_policy.modules.lazy_compile import set_compile_enabled

ENV_ID = "KP/PushT-v0"
TO, TA, H = N_OBS_STEPS, N_ACTION_STEPS, HORIZON


# Eager KAN kernels (no compile wait) and one thread: see tests/conftest.py.
pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")


def make_policy(denoiser: str = "dp_c", **config) -> DiffusionPolicy:
    cfg = dataclasses.replace(tiny_policy_config(denoiser), env_id=ENV_ID, **config)
    torch.manual_seed(0)
    policy = DiffusionPolicy(cfg)
    gen = torch.Generator().manual_seed(1)
    obs = torch.rand(200, OBS_DIM, generator=gen) * torch.tensor([512, 512, 512, 512, 6.28])
    policy.fit_normalizer(obs, torch.rand(200, ACTION_DIM, generator=gen) * 512)
    return policy


def obs_history(batch: int = 3) -> torch.Tensor:
    return torch.rand(batch, TO, OBS_DIM, generator=torch.Generator().manual_seed(2)) * 400 + 50


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("n_action_steps", 8, "horizon - n_obs_steps + 1"),
        ("n_obs_steps", 9, "n_obs_steps"),
        ("sampler", "euler", "sampler"),
        ("num_inference_steps", 101, "num_inference_steps"),
        ("horizon", 0, "horizon"),
    ],
)
def test_config_rejects_inconsistent_sizes(field, value, message):
    base = {"denoiser": "dp_c", "obs_dim": 5, "action_dim": 2, "horizon": 8, "n_obs_steps": 2}
    base["n_action_steps"] = 4
    base[field] = value
    with pytest.raises(ValueError, match=re.escape(message)):
        DiffusionPolicyConfig(**base)


def test_config_round_trips_and_rejects_unknown_keys():
    cfg = make_policy().config
    assert DiffusionPolicyConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown policy config keys"):
        DiffusionPolicyConfig.from_dict({**cfg.to_dict(), "horizn": 8})


def test_chunk_is_the_executed_slice_of_the_prediction_in_env_units():
    policy = make_policy()
    policy.set_sampling_seed(0)
    pred, chunk = policy(obs_history())
    assert pred.shape == (3, H, ACTION_DIM) and chunk.shape == (3, TA, ACTION_DIM)
    torch.testing.assert_close(chunk, pred[:, TO - 1 : TO - 1 + TA])
    # Clipped normalized samples map back inside the fitted action range (px).
    low = policy.normalizer.input_stats("action")["min"]
    high = policy.normalizer.input_stats("action")["max"]
    assert bool(((pred >= low - 1e-3) & (pred <= high + 1e-3)).all())


def test_sampling_noise_is_controlled_by_the_seed():
    policy = make_policy()
    obs = obs_history()
    policy.set_sampling_seed(5)
    first = policy(obs)[0]
    policy.set_sampling_seed(5)
    torch.testing.assert_close(policy(obs)[0], first, rtol=0, atol=0)
    policy.set_sampling_seed(6)
    assert not torch.allclose(policy(obs)[0], first)


def test_bad_observations_are_rejected():
    policy = make_policy()
    with pytest.raises(ValueError, match="obs_history must have shape"):
        policy(torch.zeros(3, TO + 1, OBS_DIM))
    bad = obs_history()
    bad[0, 0, 0] = math.nan
    with pytest.raises(ValueError, match="NaN"):
        policy(bad)
    unfitted = DiffusionPolicy(dataclasses.replace(policy.config))
    with pytest.raises(RuntimeError, match="not fitted"):
        unfitted(obs_history())


def test_actor_is_a_tensordict_module():
    actor = make_policy_actor(make_policy())
    td = actor(TensorDict({"obs_history": obs_history(2)}, batch_size=[2]))
    assert td["action_pred"].shape == (2, H, ACTION_DIM)
    assert td["action_chunk"].shape == (2, TA, ACTION_DIM)


@pytest.mark.parametrize("denoiser", ["dp_c", "kp_t"])
def test_chunked_policy_runs_a_batched_torchrl_rollout(denoiser):
    policy = make_policy(denoiser)
    calls = []
    policy.register_forward_hook(lambda module, args, out: calls.append(args[0].shape[0]))
    env = kan_policy.envs.make_env(ENV_ID, num_envs=2, seed=100000, n_obs_steps=TO, max_steps=12)
    rollout = env.rollout(12, make_chunked_policy(policy), break_when_any_done=False)
    env.close()
    assert rollout.batch_size == torch.Size([2, 12])
    # Open loop: one prediction for both envs every Ta steps.
    assert calls == [2] * (12 // TA)
    actions = rollout["action"]
    assert torch.isfinite(actions).all() and actions.shape == (2, 12, ACTION_DIM)
    # Each executed action comes from the chunk sampled at the start of its block of Ta steps.
    for block in range(12 // TA):
        chunk = rollout["action_chunk"][:, block * TA]
        torch.testing.assert_close(actions[:, block * TA : (block + 1) * TA], chunk)


def test_snapshot_round_trip_and_refusals(tmp_path):
    policy = make_policy()
    path = save_policy_snapshot(policy, tmp_path / "p.ckpt", info={"step": 7})
    assert read_snapshot_metadata(path)["info"] == {"step": 7}
    loaded, metadata = load_policy_snapshot(path, expected_env_id=ENV_ID, expected_variant="dp_c")
    assert loaded.config == policy.config and metadata["info"]["step"] == 7
    obs = obs_history()
    policy.set_sampling_seed(3)
    loaded.set_sampling_seed(3)
    torch.testing.assert_close(loaded(obs)[0], policy(obs)[0], rtol=0, atol=0)
    with pytest.raises(ValueError, match="trained for env"):
        load_policy_snapshot(path, expected_env_id="KP/PushTKeypoints-v0")
    with pytest.raises(ValueError, match="holds variant"):
        load_policy_snapshot(path, expected_variant="kp_c")
    garbage = tmp_path / "garbage.ckpt"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable kan-policy policy snapshot"):
        load_policy_snapshot(garbage)
    with pytest.raises(FileNotFoundError):
        load_policy_snapshot(tmp_path / "missing.ckpt")


def make_eval_env(first_seed, num_envs, render, max_steps=10):
    return kan_policy.envs.make_env(
        ENV_ID, num_envs=num_envs, seed=first_seed, n_obs_steps=TO, max_steps=max_steps
    )


def test_evaluate_policy_records_one_episode_per_seed():
    policy = make_policy()
    labels = EpisodeLabels(checkpoint_id="c", checkpoint_step=3, variant="DP-C", task="PushT")
    records, videos = evaluate_policy(
        policy,
        make_eval_env,
        start_seed=100000,
        episodes=3,
        num_envs=2,
        max_steps=10,
        task=get_task(ENV_ID),
        labels=labels,
        skip_seeds=[100001],
        progress=False,
    )
    assert videos == {}
    assert [r.seed for r in records] == [100000, 100002]
    for record in records:
        assert record.steps == 10 and not record.success
        assert record.positions.shape == (11, 2)
        assert math.isclose(record.execution_time, 1.0)
        assert record.checkpoint_id == "c" and record.variant == "DP-C"
    # The first recorded position is the reset state of DP's seed.
    env = kan_policy.envs.make_env(ENV_ID, seed=100000)
    reset = env.reset()
    env.close()
    np.testing.assert_allclose(records[0].positions[0], reset["agent_pos"].numpy())


def test_evaluate_policy_keeps_the_thread_count(monkeypatch):
    import torchrl

    # Closing a batched env raises the threads towards their count at torchrl's import.
    monkeypatch.setattr(torchrl, "_THREAD_POOL_INIT", 8)
    assert torch.get_num_threads() == 1  # the single_thread fixture
    evaluate_policy(
        make_policy(),
        make_eval_env,
        start_seed=100000,
        episodes=4,
        num_envs=2,
        max_steps=3,
        task=get_task(ENV_ID),
        progress=False,
    )
    assert torch.get_num_threads() == 1


@pytest.mark.parametrize("variant", ["dp_c", pytest.param("kp_c", marks=pytest.mark.slow)])
def test_compiled_sampling_matches_eager_and_leaves_the_state_alone(variant):
    policy = make_policy(variant).eval()
    keys = list(policy.state_dict())
    weights = {k: v.clone() for k, v in policy.denoiser.state_dict().items()}
    policy.set_sampling_seed(5)
    eager = policy(obs_history())[0]
    previous = set_compile_enabled(True)
    try:
        policy.compile_for_inference()
        assert policy.compiled_for_inference
        policy.set_sampling_seed(5)
        compiled = policy(obs_history())[0]
        compiled_fn = policy._sampling_denoiser
        assert compiled_fn._compiled is not None and not compiled_fn._failed
        # In-place weight updates (EMA, load_state_dict) must reach the compiled graph.
        with torch.no_grad():
            for parameter in policy.denoiser.parameters():
                parameter.mul_(1.1)
        policy.set_sampling_seed(5)
        compiled_updated = policy(obs_history())[0]
        # A copy (e.g. an EMA copy) compiles its own denoiser, never samples through this one.
        clone = copy.deepcopy(policy)
        assert clone._sampling_denoiser._compiled is None
        assert clone._sampling_denoiser.eager.__self__ is clone.denoiser
    finally:
        set_compile_enabled(previous)
    torch.testing.assert_close(compiled, eager, atol=0.05, rtol=0)  # px; fused float32 maths
    policy.compile_for_inference(False)
    assert not policy.compiled_for_inference
    policy.set_sampling_seed(5)
    eager_updated = policy(obs_history())[0]
    assert not torch.allclose(eager_updated, eager, atol=1.0)
    torch.testing.assert_close(compiled_updated, eager_updated, atol=0.05, rtol=0)
    policy.denoiser.load_state_dict(weights)
    assert list(policy.state_dict()) == keys
    policy.set_sampling_seed(5)
    assert torch.equal(policy(obs_history())[0], eager)


def test_compile_switch_off_keeps_sampling_eager():
    policy = make_policy("dp_c").eval()  # the eager_kan fixture switched compilation off
    policy.set_sampling_seed(3)
    eager = policy(obs_history())[0]
    policy.compile_for_inference()
    policy.set_sampling_seed(3)
    assert torch.equal(policy(obs_history())[0], eager)
    assert policy._sampling_denoiser._compiled is None
