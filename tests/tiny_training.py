"""A tiny offline training setup on synthetic demonstrations, shared by the training tests.

Runs go through the library's assembly (:func:`~kan_policy.agents.training.assembly.
assemble_offline_training`, the one ``kan-policy train`` uses) at the ``tiny`` preset, which
trains in milliseconds per step, so tests can run every variant, interrupt and resume runs, and
train under DDP.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.record.loggers import Logger

from kan_policy.agents.diffusion_policy import DiffusionPolicy
from kan_policy.agents.offline_training import EvaluateFn
from kan_policy.agents.policy_config import DiffusionPolicyConfig
from kan_policy.agents.training.assembly import (
    OfflineTraining,
    TrainingSettings,
    assemble_offline_training,
)
from kan_policy.agents.window_sampler import make_window_buffer

OBS_DIM, ACTION_DIM = 5, 2
HORIZON, N_OBS_STEPS, N_ACTION_STEPS = 8, 2, 4


def synthetic_demonstrations(n_episodes: int = 4, length: int = 30, seed: int = 0) -> TensorDict:
    """Episodes of a smooth 2-D trajectory whose actions are a function of the observation.

    Returns:
        Rows ``[n_episodes * length]`` with ``observation [OBS_DIM]``, ``action [ACTION_DIM]``
        (float32) and ``episode`` (int64), episodes stored contiguously in time order.
    """
    gen = torch.Generator().manual_seed(seed)
    phase = torch.rand(n_episodes, 1, generator=gen) * 2 * math.pi
    time = torch.arange(length, dtype=torch.float32) / length
    angle = phase + 2 * math.pi * time  # [E, T]
    position = torch.stack([torch.cos(angle), torch.sin(angle)], dim=-1)  # [E, T, 2]
    velocity = torch.stack([-torch.sin(angle), torch.cos(angle)], dim=-1)
    progress = time.expand(n_episodes, length).unsqueeze(-1)
    observation = torch.cat([position, velocity, progress], dim=-1)
    action = position + 0.3 * velocity
    episode = torch.arange(n_episodes).repeat_interleave(length)
    return TensorDict(
        {
            "observation": observation.reshape(-1, OBS_DIM),
            "action": action.reshape(-1, ACTION_DIM),
            "episode": episode,
        },
        batch_size=[n_episodes * length],
    )


def tiny_policy_config(variant: str) -> DiffusionPolicyConfig:
    """``variant`` at the ``tiny`` preset (horizon 8, To 2, Ta 4, DDIM 4 steps)."""
    return DiffusionPolicyConfig(
        denoiser=variant,
        preset="tiny",
        obs_dim=OBS_DIM,
        action_dim=ACTION_DIM,
        horizon=HORIZON,
        n_obs_steps=N_OBS_STEPS,
        n_action_steps=N_ACTION_STEPS,
        num_inference_steps=4,
    )


def make_tiny_run(
    variant: str,
    rows: TensorDict,
    *,
    steps: int,
    seed: int = 0,
    rank: int = 0,
    ddp: bool = False,
    batch_size: int = 16,
    lr: float = 1e-3,
    warmup_steps: int = 2,
    run_dir: Path | None = None,
    checkpoint_interval: int = 1000,
    eval_interval: int = 0,
    evaluate: EvaluateFn | None = None,
    logger: Logger | None = None,
    log_interval: int = 1,
) -> OfflineTraining:
    """A tiny run through the library's assembly: same seed -> same weights, data and noise.

    Args:
        variant: Denoiser name.
        rows: Demonstrations from :func:`synthetic_demonstrations`.
        steps: Total optimisation steps (sets the cosine schedule).
        seed: Seed of the initial weights and of every RNG stream.
        rank: Data-parallel rank (its own window and noise streams).
        ddp: Train data-parallel over the initialised process group (``batch_size`` per rank).
        batch_size: Windows per step (per rank).
        lr: Peak learning rate.
        warmup_steps: Linear warm-up steps.
        run_dir: If given, resume checkpoints go to ``run_dir/checkpoints`` and policy
            snapshots to ``run_dir/snapshots``.
        checkpoint_interval: Steps between resume checkpoints.
        eval_interval: Steps between snapshots (``0``: only at the end).
        evaluate: Evaluation callback run at every snapshot (``None``: none).
        logger: TorchRL logger of the trainer (``None``: no logging).
        log_interval: Steps between logged scalars.

    Returns:
        The assembled run; call ``run.trainer.train()``.
    """
    torch.manual_seed(seed)
    policy = DiffusionPolicy(tiny_policy_config(variant))
    policy.fit_normalizer(rows["observation"], rows["action"])
    world_size = torch.distributed.get_world_size() if ddp else 1
    settings = TrainingSettings(
        steps=steps,
        batch_size=batch_size * world_size,
        lr=lr,
        warmup_steps=warmup_steps,
        log_interval=log_interval,
        checkpoint_interval=checkpoint_interval,
        eval_interval=eval_interval,
        progress_bar=False,
    )
    return assemble_offline_training(
        policy,
        rows,
        settings,
        seed=seed,
        rank=rank,
        world_size=world_size,
        checkpoint_dir=None if run_dir is None else run_dir / "checkpoints",
        snapshot_dir=None if run_dir is None else run_dir / "snapshots",
        evaluate=evaluate,
        logger=logger,
    )


def fixed_batch_loss(policy: DiffusionPolicy, rows: TensorDict, seed: int = 123) -> float:
    """Noise-prediction loss of ``policy`` on one fixed set of windows, timesteps and noise.

    The windows, ``t`` and the noise depend on ``seed`` only, and dropout is off, so two
    calls differ only through the policy's weights.
    """
    config = policy.config
    buffer = make_window_buffer(
        rows,
        horizon=config.horizon,
        n_obs_steps=config.n_obs_steps,
        n_action_steps=config.n_action_steps,
        batch_size=256,
        generator=torch.Generator().manual_seed(seed),
    )
    loss = policy.make_loss(generator=torch.Generator().manual_seed(seed + 1), mask_padding=False)
    was_training = policy.training
    policy.eval()
    with torch.no_grad():
        value = loss(buffer.sample())["loss_diffusion"].item()
    policy.train(was_training)
    return value


def denoiser_inputs(batch, horizon, action_dim, n_obs_steps, obs_dim, seed=0):
    """Random ``(sample [B, H, A], timestep [B], obs [B, To, Do])`` for denoiser forward tests."""
    g = torch.Generator().manual_seed(seed)
    sample = torch.randn(batch, horizon, action_dim, generator=g)
    timestep = torch.randint(0, 100, (batch,), generator=g)
    obs = torch.randn(batch, n_obs_steps, obs_dim, generator=g)
    return sample, timestep, obs
