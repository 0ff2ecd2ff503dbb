"""Sanity checks of the learning pipeline on one scripted-expert Push-T demonstration.

Both checks are parametrised by ``shift``: the demonstration's observation ``i`` is paired with
its action ``i + shift``. ``shift=0`` is the pairing the dataset stores and the runner executes
(the action chosen from an observation is applied right after it); ``shift=1`` is the classic
off-by-one between a dataset and a runner, which both checks must catch.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tiny_training import TINY_OVERRIDES
from torch import nn

import kan_policy.envs
from kan_policy.agents.diffusion_loss import DiffusionChunkLoss
from kan_policy.agents.diffusion_policy import DiffusionPolicy
from kan_policy.agents.evaluation.metrics import PUSHT_METRIC_SETTINGS
from kan_policy.agents.evaluation.rollout import evaluate_policy
from kan_policy.agents.policy_config import DiffusionPolicyConfig
from kan_policy.agents.window_sampler import make_window_buffer
from kan_policy.envs.demo_collection import expert_policy_spec, run_episode

ENV_ID = "KP/PushT-v0"  # 5-D state observation: agent (x, y), block (x, y, angle)
DEMO_SEED = 0  # reset seed of the first demonstration of a collection with seed 0
N_OBS_STEPS, N_ACTION_STEPS, HORIZON = 2, 4, 8
REPLAY_TOLERANCE_PX = 0.5  # largest deviation of a replayed agent path from the recorded one


@pytest.fixture(scope="module")
def demonstration():
    """``(observations (T, 5), actions (T, 2), agent path (T + 1, 2))`` of one expert episode."""
    env = gym.make(ENV_ID)
    try:
        success, columns = run_episode(
            env, expert_policy_spec(ENV_ID).factory(DEMO_SEED), DEMO_SEED
        )
    finally:
        env.close()
    assert success
    path = np.concatenate([columns["state"][:1, :2], columns["next.agent_pos"]])
    return columns["observation"], columns["action"], path


def paired(observations, actions, shift):
    """Observation ``i`` with action ``i + shift`` (the last ``shift`` observations dropped)."""
    end = len(observations) - shift
    return observations[:end], actions[shift : shift + end]


class DatasetLookupPolicy(nn.Module):
    """An oracle that 'samples' the demonstration: it finds the current observation among the
    paired observations and returns the actions paired with it and its successors.

    Duck-types what :func:`evaluate_policy` needs from a diffusion policy (``config`` with
    ``n_action_steps``, ``set_sampling_seed``, ``forward(obs_history) -> (pred, chunk)``).
    """

    def __init__(self, observations: np.ndarray, actions: np.ndarray) -> None:
        super().__init__()
        self.observations = torch.as_tensor(observations, dtype=torch.float32)
        self.actions = torch.as_tensor(actions, dtype=torch.float32)
        self.config = type("Config", (), {"n_action_steps": N_ACTION_STEPS})()

    def set_sampling_seed(self, seed: int | None) -> None:
        """Nothing is random."""

    def forward(self, obs_history: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``obs_history (B, To, 5)`` -> ``(actions (B, Ta, 2), the same)``, px."""
        current = obs_history[:, -1]
        index = torch.cdist(current, self.observations).argmin(dim=-1)
        steps = (index[:, None] + torch.arange(N_ACTION_STEPS)).clamp(max=len(self.actions) - 1)
        chunk = self.actions[steps]
        return chunk, chunk


def make_env(first_seed: int, num_envs: int, render: bool):
    return kan_policy.envs.make_env(
        ENV_ID, num_envs=num_envs, seed=first_seed, n_obs_steps=N_OBS_STEPS, max_steps=300
    )


@pytest.mark.parametrize("shift", [0, 1])
def test_replaying_the_demonstration_through_the_runner_reproduces_it(demonstration, shift):
    observations, actions, recorded_path = demonstration
    policy = DatasetLookupPolicy(*paired(observations, actions, shift))
    (record,), _ = evaluate_policy(
        policy,
        make_env,
        start_seed=DEMO_SEED,
        episodes=1,
        num_envs=1,
        max_steps=300,
        dt=0.1,
        settings=PUSHT_METRIC_SETTINGS,
        progress=False,
    )
    steps = min(len(record.positions), len(recorded_path))
    deviation = np.abs(record.positions[:steps] - recorded_path[:steps]).max()
    reproduced = record.success and deviation < REPLAY_TOLERANCE_PX
    assert reproduced == (shift == 0), (record.success, deviation, record.steps)


def overfit_chunk_error(observations, actions, shift, *, steps, seed=0):
    """Train a tiny DP-C (x0 prediction) on the paired demonstration; return the mean distance,
    px, between its sampled chunks and the recorded actions at every step of the demonstration.
    """
    torch.manual_seed(seed)
    obs, act = paired(observations, actions, shift)
    rows = TensorDict(
        {
            "observation": torch.as_tensor(obs, dtype=torch.float32),
            "action": torch.as_tensor(act, dtype=torch.float32),
            "episode": torch.zeros(len(obs), dtype=torch.int64),
        },
        batch_size=[len(obs)],
    )
    config = DiffusionPolicyConfig(
        denoiser="dp_c",
        obs_dim=obs.shape[-1],
        action_dim=act.shape[-1],
        horizon=HORIZON,
        n_obs_steps=N_OBS_STEPS,
        n_action_steps=N_ACTION_STEPS,
        num_inference_steps=4,
        prediction_type="sample",
        denoiser_overrides=TINY_OVERRIDES["dp_c"],
    )
    policy = DiffusionPolicy(config)
    policy.fit_normalizer(rows["observation"], rows["action"])
    buffer = make_window_buffer(
        rows,
        horizon=HORIZON,
        n_obs_steps=N_OBS_STEPS,
        n_action_steps=N_ACTION_STEPS,
        batch_size=32,
        generator=torch.Generator().manual_seed(seed),
    )
    loss_module = DiffusionChunkLoss(
        policy,
        n_obs_steps=N_OBS_STEPS,
        generator=torch.Generator().manual_seed(seed + 1),
        mask_padding=False,
    )
    optimizer = torch.optim.AdamW(policy.parameters(), lr=3e-3, weight_decay=0.0)
    for _ in range(steps):
        loss = loss_module(buffer.sample())["loss_diffusion"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    # Every step i of the recorded demonstration: history (obs[i-1], obs[i]), chunk vs a[i : i+Ta].
    recorded_obs = torch.as_tensor(observations, dtype=torch.float32)
    recorded_act = torch.as_tensor(actions, dtype=torch.float32)
    index = torch.arange(len(recorded_obs))
    history = torch.stack([recorded_obs[(index - 1).clamp(min=0)], recorded_obs], dim=1)
    targets = recorded_act[
        (index[:, None] + torch.arange(N_ACTION_STEPS)).clamp(max=len(index) - 1)
    ]
    policy.eval()
    policy.set_sampling_seed(0)
    with torch.no_grad():
        _, chunks = policy(history)
    return float((chunks - targets).norm(dim=-1).mean())
