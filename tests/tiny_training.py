"""A tiny offline training setup on synthetic demonstrations, shared by the training tests.

It assembles the library pieces the recipes use (window buffer, chunk loss, AdamW, EMA and
``make_offline_trainer``) at sizes that train in milliseconds per step, so tests can run every
variant, interrupt and resume runs, and train under DDP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDict
from torch import nn
from torchrl.record.loggers import Logger
from torchrl.trainers import Trainer

from kan_policy.agents.diffusion_loss import DiffusionChunkLoss
from kan_policy.agents.diffusion_policy import DiffusionPolicy
from kan_policy.agents.ema import EMAModel
from kan_policy.agents.offline_training import EvaluateFn, make_offline_trainer, make_optimizer
from kan_policy.agents.policy_config import DiffusionPolicyConfig
from kan_policy.agents.window_sampler import make_window_buffer

OBS_DIM, ACTION_DIM = 5, 2
HORIZON, N_OBS_STEPS, N_ACTION_STEPS = 8, 2, 4

_TINY_UNET = {"down_dims": [16, 32], "diffusion_step_embed_dim": 16, "n_groups": 4}
_TINY_TRANSFORMER = {"n_layer": 1, "n_head": 2, "n_emb": 32}
#: Architecture overrides that make every variant train in a few milliseconds per step.
TINY_OVERRIDES = {
    "dp_c": _TINY_UNET,
    "kp_c": {**_TINY_UNET, "embed_dims": [32, 16, 24], "kan_grid_size": 3},
    "dp_c_groupkan": _TINY_UNET,
    "dp_t": _TINY_TRANSFORMER,
    "kp_t": {**_TINY_TRANSFORMER, "head_num_groups": 4},
    "dp_t_kanlinear": {**_TINY_TRANSFORMER, "kan_grid_size": 3},
}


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
    """The policy config of ``variant`` at tiny widths (horizon 8, To 2, Ta 4, DDIM 4 steps)."""
    return DiffusionPolicyConfig(
        denoiser=variant,
        obs_dim=OBS_DIM,
        action_dim=ACTION_DIM,
        horizon=HORIZON,
        n_obs_steps=N_OBS_STEPS,
        n_action_steps=N_ACTION_STEPS,
        num_inference_steps=4,
        denoiser_overrides=TINY_OVERRIDES[variant],
    )


@dataclass
class TinyRun:
    """The objects of one tiny training run (what a test inspects)."""

    trainer: Trainer
    policy: DiffusionPolicy
    ema: EMAModel
    optimizer: torch.optim.Optimizer
    loss_module: nn.Module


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
) -> TinyRun:
    """Build a tiny run as the recipes do: same seed -> same weights, data and noise streams.

    Args:
        variant: Denoiser name.
        rows: Demonstrations from :func:`synthetic_demonstrations`.
        steps: Total optimisation steps (sets the cosine schedule).
        seed: Seed of the initial weights and of every RNG stream.
        rank: Data-parallel rank (offsets the window and noise streams).
        ddp: Wrap the loss in ``DistributedDataParallel`` (needs a process group).
        batch_size: Windows per step.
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
    config = tiny_policy_config(variant)
    policy = DiffusionPolicy(config)
    policy.fit_normalizer(rows["observation"], rows["action"])
    sample_generator = torch.Generator().manual_seed(1000 * seed + rank)
    buffer = make_window_buffer(
        rows,
        horizon=config.horizon,
        n_obs_steps=config.n_obs_steps,
        n_action_steps=config.n_action_steps,
        batch_size=batch_size,
        generator=sample_generator,
    )
    loss_generator = torch.Generator().manual_seed(1000 * seed + 500 + rank)
    loss_module: nn.Module = DiffusionChunkLoss(
        policy, n_obs_steps=config.n_obs_steps, generator=loss_generator, mask_padding=False
    )
    if ddp:
        loss_module = nn.parallel.DistributedDataParallel(loss_module)
    optimizer = make_optimizer(policy, lr=lr, betas=(0.95, 0.999), weight_decay=1e-6)
    ema = EMAModel(policy, power=0.75, max_value=0.9999)
    trainer = make_offline_trainer(
        loss_module=loss_module,
        policy=policy,
        optimizer=optimizer,
        buffer=buffer,
        sample_generator=sample_generator,
        loss_generator=loss_generator,
        total_steps=steps,
        warmup_steps=warmup_steps,
        ema=ema,
        checkpoint_dir=None if run_dir is None else run_dir / "checkpoints",
        checkpoint_interval=checkpoint_interval,
        snapshot_dir=None if run_dir is None else run_dir / "snapshots",
        eval_interval=eval_interval,
        evaluate=evaluate,
        logger=logger,
        log_interval=log_interval,
        progress_bar=False,
        batch_size=batch_size,
    )
    return TinyRun(trainer, policy, ema, optimizer, loss_module)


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
    loss = DiffusionChunkLoss(
        policy,
        n_obs_steps=config.n_obs_steps,
        generator=torch.Generator().manual_seed(seed + 1),
        mask_padding=False,
    )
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
