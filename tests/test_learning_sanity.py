"""Sanity checks of the learning pipeline: replaying a Push-T demo and overfitting one episode.

Both checks are parametrised by ``shift``: observation ``i`` is paired with action ``i + shift``.
``shift=0`` is the pairing the dataset stores and the runner executes
(the action chosen from an observation is applied right after it); ``shift=1`` is the classic
off-by-one between a dataset and a runner, which both checks must catch.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torch import nn

import kan_policy.envs
from kan_policy.agents.diffusion_policy import DiffusionPolicy
from kan_policy.agents.evaluation.rollout import evaluate_policy
from kan_policy.agents.policy_config import DiffusionPolicyConfig
from kan_policy.agents.training.assembly import TrainingSettings, assemble_offline_training
from kan_policy.envs.demo_collection import expert_policy_spec, run_episode
from kan_policy.envs.task_registry import get_task

ENV_ID = "KP/PushT-v0"  # 5-D state observation: agent (x, y), block (x, y, angle)
DEMO_SEED = 0  # reset seed of the first demonstration of a collection with seed 0
N_OBS_STEPS, N_ACTION_STEPS = 2, 4
REPLAY_TOLERANCE_PX = 0.5  # largest deviation of a replayed agent path from the recorded one
# Largest executed-action error after overfitting (measured: 26 aligned, about 200 shifted).
OVERFIT_TOLERANCE = 50.0
# Optimisation steps to overfit the episode, per denoiser: the transformer (N(0, 0.02) init,
# pre-LN) needs more than the U-Net (measured with lr 3e-3: 26 / 17 aligned, ~240 shifted; at 80
# steps the tiny transformer still errs by ~230 aligned).
OVERFIT_STEPS = {"dp_c": 80, "dp_t": 400}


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


# ----------------------------------------------------------------------------- overfitting


def alternating_episode(length: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``(observations (L + 1, 5), actions (L + 1, 2))`` whose actions flip sign every step.

    Observation ``t`` carries the step's parity, so the action chosen from it is predictable;
    a one-step misalignment swaps ``+100`` and ``-100`` (an error of about 200).
    """
    t = torch.arange(length + 1, dtype=torch.float32)
    parity = torch.where(t % 2 == 0, 1.0, -1.0)
    observations = torch.stack([t / length, parity, *torch.zeros(3, length + 1)], dim=-1)
    return observations, torch.stack([100 * parity + t, -50 * parity], dim=-1)


@pytest.mark.usefixtures("single_thread")
@pytest.mark.parametrize("denoiser", sorted(OVERFIT_STEPS))
@pytest.mark.parametrize("shift", [0, 1])
def test_a_policy_overfit_on_one_episode_executes_the_actions_of_its_observations(shift, denoiser):
    """Window sampler -> loss -> Trainer -> sampling -> chunk slicing keep obs/action aligned.

    The transformer also checks its causal memory mask: action token t sees observations <= t.
    """
    length = 32
    observations, actions = alternating_episode(length)
    obs, act = paired(observations.numpy(), actions.numpy(), shift)
    rows = TensorDict(
        {
            "observation": torch.as_tensor(obs[:length]),
            "action": torch.as_tensor(act[:length]),
            "episode": torch.zeros(length, dtype=torch.long),
        },
        batch_size=[length],
    )
    torch.manual_seed(0)
    config = DiffusionPolicyConfig(
        denoiser=denoiser,
        preset="tiny",
        obs_dim=5,
        action_dim=2,
        horizon=8,
        n_obs_steps=N_OBS_STEPS,
        n_action_steps=N_ACTION_STEPS,
        prediction_type="sample",
        num_inference_steps=4,
    )
    policy = DiffusionPolicy(config)
    policy.fit_normalizer(rows["observation"], rows["action"])
    settings = TrainingSettings(
        steps=OVERFIT_STEPS[denoiser], batch_size=32, lr=3e-3, warmup_steps=10, progress_bar=False
    )
    assemble_offline_training(policy, rows, settings, seed=0).trainer.train()

    policy.eval()
    policy.set_sampling_seed(0)
    steps = torch.arange(N_OBS_STEPS - 1, length - N_ACTION_STEPS)
    history = torch.stack([observations[steps + k - 1] for k in range(N_OBS_STEPS)], dim=1)
    _, chunk = policy(history)
    expected = torch.stack([actions[steps + k] for k in range(N_ACTION_STEPS)], dim=1)
    worst_error = (chunk - expected).norm(dim=-1).max().item()  # the flip costs ~200
    assert (worst_error < OVERFIT_TOLERANCE) == (shift == 0), worst_error
