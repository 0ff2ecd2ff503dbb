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
from torch import nn

import kan_policy.envs
from kan_policy.agents.evaluation.rollout import evaluate_policy
from kan_policy.envs.demo_collection import expert_policy_spec, run_episode
from kan_policy.envs.task_registry import get_task

ENV_ID = "KP/PushT-v0"  # 5-D state observation: agent (x, y), block (x, y, angle)
DEMO_SEED = 0  # reset seed of the first demonstration of a collection with seed 0
N_OBS_STEPS, N_ACTION_STEPS = 2, 4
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
        max_steps=get_task(ENV_ID).max_episode_steps,
        task=get_task(ENV_ID),
        progress=False,
    )
    steps = min(len(record.positions), len(recorded_path))
    deviation = np.abs(record.positions[:steps] - recorded_path[:steps]).max()
    reproduced = record.success and deviation < REPLAY_TOLERANCE_PX
    assert reproduced == (shift == 0), (record.success, deviation, record.steps)
