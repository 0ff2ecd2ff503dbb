"""The offline training assembly: window buffer -> loss -> AdamW -> EMA -> Trainer with hooks.

One function builds it from typed settings; the Hydra run (:mod:`.offline_run`), the tests and
the benchmarks all call it, so they train the same way (same RNG streams for the same seed).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torchrl.data import TensorDictReplayBuffer
from torchrl.record.loggers import Logger
from torchrl.trainers import Trainer

from kan_policy.agents.chunked_policy import ChunkedPolicy
from kan_policy.agents.ema import EMAModel
from kan_policy.agents.offline_training import (
    COSINE,
    EvaluateFn,
    make_offline_trainer,
    make_optimizer,
)
from kan_policy.agents.training.config_schema import check_batch_split
from kan_policy.agents.window_sampler import make_window_buffer


@dataclass(frozen=True)
class TrainingSettings:
    """How one run optimises (the ``train``/``optim`` sections of the training config).

    Attributes:
        steps: Optimisation steps.
        batch_size: Windows per step over all data-parallel ranks.
        lr: Peak learning rate of the warm-up + cosine schedule.
        betas: AdamW betas.
        weight_decay: AdamW weight decay (decay groups only).
        warmup_steps: Linear warm-up steps.
        lr_schedule: What follows the warm-up: ``cosine`` decay to 0 or ``constant``.
        clip_norm: Gradient-norm clip (``None``: none).
        ema_power: Power of the EMA warm-up (Diffusion Policy: 0.75).
        ema_max_decay: Largest EMA decay.
        mask_padding: Exclude the padded steps of windows from the loss.
        log_interval: Steps between logged scalars.
        checkpoint_interval: Steps between resume checkpoints.
        eval_interval: Steps between snapshots/evaluations (``0``: only at the end).
        progress_bar: Show a tqdm bar (rank 0).
        device: Training device.
    """

    steps: int
    batch_size: int
    lr: float
    betas: tuple[float, float] = (0.95, 0.999)
    weight_decay: float = 1e-6
    warmup_steps: int = 500
    lr_schedule: str = COSINE
    clip_norm: float | None = 1.0
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999
    mask_padding: bool = False
    log_interval: int = 100
    checkpoint_interval: int = 500
    eval_interval: int = 0
    progress_bar: bool = True
    device: str = "cpu"


@dataclass
class OfflineTraining:
    """The assembled run: call ``trainer.train()`` (inside ``trainer.stop_on_signal()``)."""

    trainer: Trainer
    policy: ChunkedPolicy
    ema: EMAModel
    optimizer: torch.optim.Optimizer
    loss_module: nn.Module
    buffer: TensorDictReplayBuffer
    sample_generator: torch.Generator
    loss_generator: torch.Generator


def window_stream_seed(seed: int, rank: int, step: int = 0) -> int:
    """Seed of the window-sampling stream of ``rank`` (``step``: reseeding after a resume)."""
    return 1_000_003 * seed + 7919 * step + rank


def loss_stream_seed(seed: int, rank: int, step: int = 0) -> int:
    """Seed of the loss's own stream (diffusion steps, noise) of ``rank``."""
    return 2_000_003 * seed + 7919 * step + rank


def assemble_offline_training(
    policy: ChunkedPolicy,
    rows: TensorDict,
    settings: TrainingSettings,
    *,
    seed: int,
    rank: int = 0,
    world_size: int = 1,
    checkpoint_dir: str | Path | None = None,
    snapshot_dir: str | Path | None = None,
    evaluate: EvaluateFn | None = None,
    logger: Logger | None = None,
    checkpoint_metadata: Mapping[str, Any] | None = None,
) -> OfflineTraining:
    """Build the offline run of ``policy`` on demonstration ``rows``.

    Args:
        policy: The policy, its normalizer fitted, on ``settings.device``.
        rows: Demonstration rows ``[N]`` with ``observation``, ``action`` and ``episode``.
        settings: Optimisation settings.
        seed: Training seed of the RNG streams (the weights are initialised by the caller).
        rank: Data-parallel rank (its own window and loss streams).
        world_size: Data-parallel ranks; above 1 the loss is wrapped in DDP (needs a process
            group) and each rank samples ``batch_size // world_size`` windows.
        checkpoint_dir: Resume checkpoints (``None``: none, e.g. on ranks other than 0).
        snapshot_dir: EMA policy snapshots (``None``: none).
        evaluate: Callback on the EMA policy at every snapshot.
        logger: TorchRL logger (``None``: no logging).
        checkpoint_metadata: JSON metadata of every resume checkpoint and snapshot.

    Returns:
        The assembled run.

    Raises:
        ValueError: ``batch_size`` does not split over the ranks.
    """
    check_batch_split(settings.batch_size, world_size, f"the {world_size} ranks")
    config = policy.config
    sample_generator = torch.Generator().manual_seed(window_stream_seed(seed, rank))
    buffer = make_window_buffer(
        rows,
        horizon=config.horizon,
        n_obs_steps=config.n_obs_steps,
        n_action_steps=config.n_action_steps,
        batch_size=settings.batch_size // world_size,
        generator=sample_generator,
    )
    loss_generator = torch.Generator(device=settings.device).manual_seed(
        loss_stream_seed(seed, rank)
    )
    loss_module = policy.make_loss(generator=loss_generator, mask_padding=settings.mask_padding)
    if world_size > 1:
        loss_module = DistributedDataParallel(loss_module)
    optimizer = make_optimizer(
        policy, lr=settings.lr, betas=settings.betas, weight_decay=settings.weight_decay
    )
    ema = EMAModel(policy, power=settings.ema_power, max_value=settings.ema_max_decay)
    trainer = make_offline_trainer(
        loss_module=loss_module,
        policy=policy,
        optimizer=optimizer,
        buffer=buffer,
        sample_generator=sample_generator,
        loss_generator=loss_generator,
        total_steps=settings.steps,
        warmup_steps=settings.warmup_steps,
        lr_schedule=settings.lr_schedule,
        ema=ema,
        checkpoint_dir=checkpoint_dir,
        checkpoint_interval=settings.checkpoint_interval,
        snapshot_dir=snapshot_dir,
        eval_interval=settings.eval_interval,
        evaluate=evaluate,
        logger=logger,
        log_interval=settings.log_interval,
        clip_norm=settings.clip_norm,
        progress_bar=settings.progress_bar,
        device=settings.device,
        batch_size=settings.batch_size,
        checkpoint_metadata=checkpoint_metadata,
    )
    return OfflineTraining(
        trainer, policy, ema, optimizer, loss_module, buffer, sample_generator, loss_generator
    )
