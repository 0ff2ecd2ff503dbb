"""Offline training of chunked policies with ``torchrl.trainers.Trainer``.

TorchRL's ``Trainer`` is built around a data collector. Offline, a stand-in collector
(:class:`OfflineTicker`) yields one empty frame per optimisation step, so the trainer's frame
counter *is* the step counter (logging, checkpoint and evaluation intervals are in steps), and
hooks do the rest: :class:`WindowBatchHook` samples demonstration windows, an
``LRSchedulerHook`` steps a warm-up + cosine schedule, :class:`EMAHook` keeps Diffusion Policy's
EMA, :class:`EvaluationHook` evaluates the EMA policy and writes policy snapshots, and
``torchrl.checkpoint`` checkpoints everything needed to resume (never the dataset).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.checkpoint import Checkpoint, CheckpointRotation
from torchrl.data import TensorDictReplayBuffer
from torchrl.record.loggers import Logger
from torchrl.trainers import LRSchedulerHook, Trainer, TrainerHookBase
from torchrl.trainers.trainers import DefaultOptimizationStepper
from typing_extensions import override

from kan_policy.agents.checkpoint_integrity import VerifiedCheckpoint
from kan_policy.agents.chunked_policy import ChunkedPolicy
from kan_policy.agents.ema import EMAModel
from kan_policy.agents.policy_checkpoint import save_policy_snapshot

EvaluateFn = Callable[[ChunkedPolicy], Mapping[str, float]]
_training_clock = time.perf_counter  # s; the clock of the snapshots' ``train_seconds``


class OfflineTicker:
    """Stand-in collector: an endless stream of empty one-frame batches (one per optim step)."""

    init_random_frames = 0

    def __iter__(self):
        while True:
            yield TensorDict(batch_size=[1])

    def shutdown(self) -> None:
        """Nothing to release."""

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        """Seeding is done by the samplers' generators."""
        return seed

    def state_dict(self) -> dict[str, Any]:
        """Stateless."""
        return {}

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        """Stateless."""

    def update_policy_weights_(self, *args: Any, **kwargs: Any) -> None:
        """No remote policy to update (called by ``Trainer.load_from_file``)."""


class WindowBatchHook(TrainerHookBase):
    """``process_optim_batch``: replace the empty batch by ``[B, H]`` demonstration windows.

    The hook owns the sampling generator, so checkpoints restore the exact window stream.

    Args:
        buffer: Replay buffer whose ``sample()`` returns ``[B, H]`` windows.
        generator: The buffer's generator (passed to it as ``generator=``).
        device: Device the batch is moved to.
    """

    def __init__(
        self,
        buffer: TensorDictReplayBuffer,
        generator: torch.Generator,
        device: torch.device | str = "cpu",
    ) -> None:
        self.buffer = buffer
        self.generator = generator
        self.device = torch.device(device)

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        """Ignore the stand-in batch; return ``[B, H]`` windows on the training device."""
        return self.buffer.sample().to(self.device)

    @override
    def state_dict(self) -> dict[str, Any]:
        return {
            "generator": self.generator.get_state(),
            "sampler": self.buffer.sampler.state_dict(),
        }

    @override
    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.generator.set_state(state_dict["generator"])
        self.buffer.sampler.load_state_dict(state_dict["sampler"])

    @override
    def register(self, trainer: Trainer, name: str = "window_sampler") -> None:
        trainer.register_op("process_optim_batch", self)
        trainer.register_module(name, self)


class GeneratorHook(TrainerHookBase):
    """Checkpoints a ``torch.Generator`` (e.g. the loss's timestep and noise stream)."""

    def __init__(self, generator: torch.Generator) -> None:
        self.generator = generator

    @override
    def state_dict(self) -> dict[str, Any]:
        return {"generator": self.generator.get_state()}

    @override
    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.generator.set_state(state_dict["generator"])

    @override
    def register(self, trainer: Trainer, name: str = "loss_generator") -> None:
        trainer.register_module(name, self)


class EMAHook(TrainerHookBase):
    """``post_optim``: fold the trained weights into Diffusion Policy's EMA copy.

    Args:
        policy: The policy being trained.
        ema: Its :class:`~kan_policy.agents.ema.EMAModel`.
    """

    def __init__(self, policy: nn.Module, ema: EMAModel) -> None:
        self.policy = policy
        self.ema = ema

    def __call__(self) -> None:
        """One EMA update with the weights after the latest optimiser step."""
        self.ema.update(self.policy)

    @override
    def state_dict(self) -> dict[str, Any]:
        return self.ema.state_dict()

    @override
    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.ema.load_state_dict(state_dict)

    @override
    def register(self, trainer: Trainer, name: str = "ema") -> None:
        trainer.register_op("post_optim", self)
        trainer.register_module(name, self)


class _StatelessHook(TrainerHookBase):
    """A hook with nothing to checkpoint."""

    @override
    def state_dict(self) -> dict[str, Any]:
        return {}

    @override
    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        pass


class CollectiveStopHook(_StatelessHook):
    """``post_steps``: under DDP, a stop requested on any rank (Ctrl-C, SIGTERM) stops every rank.

    Each rank catches its signal at its own step boundary; without agreement one rank would
    leave while the others wait forever in the next gradient all-reduce. One all-reduce of a
    single flag per step (MAX) makes all ranks stop after the same step, so rank 0's final
    checkpoint is the state every rank holds.
    """

    def __init__(self, trainer: Trainer) -> None:
        self.trainer = trainer

    def __call__(self) -> None:
        """Agree on stopping after this step."""
        # Trainer keeps the flag private; request_stop is its public setter.
        flag = torch.tensor([float(getattr(self.trainer, "_stop_training", False))])
        torch.distributed.all_reduce(flag, op=torch.distributed.ReduceOp.MAX)
        if flag.item() and not getattr(self.trainer, "_stop_training", False):
            self.trainer.request_stop("another rank received a stop signal")

    @override
    def register(self, trainer: Trainer, name: str = "collective_stop") -> None:
        trainer.register_op("post_steps", self)


class ProgressLogHook(_StatelessHook):
    """``post_optim_complete_log``: loss and samples/s for the progress bar and the logger."""

    def __init__(self, batch_size: int) -> None:
        self.batch_size = batch_size
        self._last_time: float | None = None
        self._rate = 0.0

    def __call__(self, optim_steps: int, average_losses: TensorDictBase | None) -> dict[str, Any]:
        """Scalars to log after an optimisation step (shown in the progress bar)."""
        now = time.perf_counter()
        if self._last_time is not None:
            rate = self.batch_size / max(now - self._last_time, 1e-9)
            self._rate = rate if self._rate == 0 else 0.95 * self._rate + 0.05 * rate
        self._last_time = now
        out: dict[str, Any] = {"train/samples_per_s": self._rate, "log_pbar": True}
        if average_losses is not None:
            # The total the optimizer minimises: TorchRL sums every ``loss_*`` entry.
            terms = [v for k, v in average_losses.items() if str(k).startswith("loss_")]
            out["train/loss"] = float(sum(terms))
        return out

    @override
    def register(self, trainer: Trainer, name: str = "progress") -> None:
        trainer.register_op("post_optim_complete_log", self)


EVALUATION_HOOK_NAME = "evaluation"


def checkpoint_has_training_clock(path: str | Path) -> bool:
    """Whether a resume checkpoint holds :class:`EvaluationHook`'s training clock.

    Every rank-0 checkpoint with snapshots has it; checkpoints written before the hook carried
    the clock do not. TorchRL stores a trainer's registered modules as ``trainer_module.<name>``.
    """
    components = Checkpoint.manifest(path).get("components", {})
    return f"trainer_module.{EVALUATION_HOOK_NAME}" in components


class EvaluationHook(TrainerHookBase):
    """``post_steps``: every ``interval`` steps (and at the end) snapshot and evaluate the EMA.

    Snapshots go to ``snapshot_dir/step_{step:07d}.ckpt`` (plus ``last.ckpt``) so the paper's
    protocol can select checkpoints later; the evaluation results are stored in their metadata
    and logged under ``eval/``. Each snapshot's info also holds ``train_seconds``: the wall time
    spent training up to its step, s, with the evaluations and snapshot writing left out. That
    clock is part of the hook's checkpointed state, so it continues across resumed sessions (the
    time of steps lost to a crash and redone is not counted twice).

    Args:
        trainer: The trainer (read for the step count and the logger).
        ema: The EMA copy to evaluate and save.
        snapshot_dir: Where snapshots are written.
        interval: Steps between evaluations (``0``: only at the end).
        total_steps: Final step (always evaluated).
        evaluate: ``evaluate(policy) -> {metric: value}``, or ``None`` to only save snapshots.
        info: Provenance stored in every snapshot (e.g. training seed).
    """

    def __init__(
        self,
        trainer: Trainer,
        ema: EMAModel,
        snapshot_dir: str | Path,
        *,
        interval: int,
        total_steps: int,
        evaluate: EvaluateFn | None = None,
        info: Mapping[str, Any] | None = None,
    ) -> None:
        self.trainer = trainer
        self.ema = ema
        self.snapshot_dir = Path(snapshot_dir)
        self.interval = interval
        self.total_steps = total_steps
        self.evaluate = evaluate
        self.info = dict(info or {})
        self.last_results: dict[str, float] = {}
        self.train_seconds = 0.0
        self._clock_mark: float | None = None

    def start_clock(self) -> None:
        """``setup``: training (re)starts now."""
        self._clock_mark = _training_clock()

    def __call__(self) -> None:
        """Snapshot and evaluate if the current step is due."""
        if self._clock_mark is not None:
            self.train_seconds += _training_clock() - self._clock_mark
        step = self.trainer.collected_frames
        due = step == self.total_steps or (self.interval > 0 and step % self.interval == 0)
        if due:
            self._snapshot(step)
        self._clock_mark = _training_clock()

    def _snapshot(self, step: int) -> None:
        policy = self.ema.module
        results: dict[str, float] = {}
        if self.evaluate is not None:
            was_training = policy.training
            policy.eval()
            results = {key: float(value) for key, value in self.evaluate(policy).items()}
            policy.train(was_training)
            for key, value in results.items():
                if self.trainer.logger is not None:
                    self.trainer.logger.log_scalar(f"eval/{key}", value, step=step)
                if self.trainer.progress_bar:
                    self.trainer._pbar_str[f"eval/{key}"] = value
        self.last_results = results
        info = {**self.info, "step": step, "eval": results, "train_seconds": self.train_seconds}
        self.snapshot_dir.mkdir(parents=True, exist_ok=True)
        save_policy_snapshot(policy, self.snapshot_dir / f"step_{step:07d}.ckpt", info=info)
        save_policy_snapshot(policy, self.snapshot_dir / "last.ckpt", info=info)

    @override
    def state_dict(self) -> dict[str, Any]:
        return {"train_seconds": torch.tensor(self.train_seconds, dtype=torch.float64)}

    @override
    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.train_seconds = float(state_dict["train_seconds"])

    @override
    def register(self, trainer: Trainer, name: str = EVALUATION_HOOK_NAME) -> None:
        trainer.register_op("setup", self.start_clock)
        trainer.register_op("post_steps", self)
        trainer.register_module(name, self)


def make_optimizer(
    policy: ChunkedPolicy,
    *,
    lr: float,
    betas: tuple[float, float],
    weight_decay: float,
) -> torch.optim.AdamW:
    """AdamW over the policy's own parameter groups (:meth:`ChunkedPolicy.optim_groups`).

    Diffusion transformers split decay / no-decay parameters as Diffusion Policy; rational
    coefficients of Group-KAN heads are in the no-decay group, never dropped. The fused
    implementation is used when every parameter is a floating-point CPU or CUDA tensor (the same
    update; on the cpu preset of KP-C it takes 4 ms instead of 17 ms per step).

    Raises:
        RuntimeError: The groups leave out a trainable parameter.
    """
    groups = policy.optim_groups(weight_decay)
    grouped = {id(p) for group in groups for p in group["params"]}
    missing = [n for n, p in policy.named_parameters() if p.requires_grad and id(p) not in grouped]
    if missing:
        raise RuntimeError(f"parameters missing from the optimizer groups: {missing[:5]}")
    fused = all(
        p.device.type in ("cpu", "cuda") and p.is_floating_point()
        for group in groups
        for p in group["params"]
    )
    return torch.optim.AdamW(groups, lr=lr, betas=betas, weight_decay=weight_decay, fused=fused)


#: The ``optim.schedule`` settings: decay to 0 at the last step (diffusers' ``cosine``, Diffusion
#: Policy's) or hold the peak after the warm-up (diffusers' ``constant_with_warmup``).
COSINE, CONSTANT = "cosine", "constant"
LR_SCHEDULES = (COSINE, CONSTANT)


def make_lr_schedule(
    optimizer: torch.optim.Optimizer, *, kind: str, warmup_steps: int, total_steps: int
) -> torch.optim.lr_scheduler.LambdaLR:
    """Linear warm-up from 0, then ``kind``: cosine decay to 0 at ``total_steps``, or constant.

    Raises:
        ValueError: An unknown ``kind`` or negative/zero step counts.
    """
    if kind not in LR_SCHEDULES:
        raise ValueError(f"lr schedule must be one of {list(LR_SCHEDULES)}, got {kind!r}")
    if warmup_steps < 0 or total_steps < 1:
        raise ValueError(
            f"need warmup_steps >= 0 and total_steps >= 1, got {warmup_steps}, {total_steps}"
        )

    def factor(step: int) -> float:
        if step < warmup_steps:
            return step / max(1, warmup_steps)
        if kind == CONSTANT:
            return 1.0
        progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
        return max(0.0, 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress))))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


def make_offline_trainer(
    *,
    loss_module: nn.Module,
    policy: ChunkedPolicy,
    optimizer: torch.optim.Optimizer,
    buffer: TensorDictReplayBuffer,
    sample_generator: torch.Generator,
    loss_generator: torch.Generator,
    total_steps: int,
    warmup_steps: int,
    ema: EMAModel,
    lr_schedule: str = COSINE,
    checkpoint_dir: str | Path | None,
    checkpoint_interval: int,
    snapshot_dir: str | Path | None,
    eval_interval: int,
    evaluate: EvaluateFn | None = None,
    logger: Logger | None = None,
    log_interval: int = 100,
    clip_norm: float | None = 1.0,
    progress_bar: bool = True,
    device: torch.device | str = "cpu",
    batch_size: int,
    checkpoint_metadata: Mapping[str, Any] | None = None,
) -> Trainer:
    """Assemble the offline ``Trainer`` with its hooks.

    Args:
        loss_module: The diffusion loss (possibly wrapped in DDP).
        policy: The trained policy (unwrapped), tracked by the EMA.
        optimizer: Optimizer over the loss's parameters.
        buffer: Window replay buffer (not checkpointed; only its generator is).
        sample_generator: The buffer's generator.
        loss_generator: The loss's timestep/noise generator.
        total_steps: Optimisation steps.
        warmup_steps: Linear warm-up steps of the learning-rate schedule.
        ema: EMA of ``policy``.
        lr_schedule: What follows the warm-up (:data:`LR_SCHEDULES`).
        checkpoint_dir: Resume checkpoints (``None``: none, e.g. on non-zero DDP ranks).
        checkpoint_interval: Steps between resume checkpoints.
        snapshot_dir: Policy snapshots for evaluation (``None``: none).
        eval_interval: Steps between evaluations/snapshots (``0``: only at the end).
        evaluate: Evaluation callback run on the EMA policy.
        logger: TorchRL logger (``None`` disables logging).
        log_interval: Steps between logged training scalars.
        clip_norm: Gradient-norm clip (``None``: no clipping).
        progress_bar: Show a tqdm bar with loss and samples/s.
        device: Training device.
        batch_size: Windows per step (for samples/s).
        checkpoint_metadata: JSON metadata stored in each resume checkpoint's manifest.

    Returns:
        A trainer; call ``train()`` (inside ``trainer.stop_on_signal()`` for clean Ctrl-C).
    """
    rotation = None
    checkpoint = None
    if checkpoint_dir is not None:
        checkpoint = VerifiedCheckpoint(format="directory")
        rotation = CheckpointRotation(checkpoint_dir, keep_last=2)
    metadata = dict(checkpoint_metadata or {})
    trainer = Trainer(
        collector=OfflineTicker(),
        total_frames=total_steps,
        frame_skip=1,
        optim_steps_per_batch=1,
        loss_module=loss_module,
        optimizer=optimizer,
        optimization_stepper=DefaultOptimizationStepper(),
        logger=logger,
        clip_grad_norm=clip_norm is not None,
        clip_norm=clip_norm,
        progress_bar=progress_bar,
        save_trainer_interval=checkpoint_interval - 1,
        log_interval=max(log_interval - 1, 0),
        checkpoint=checkpoint,
        checkpoint_rotation=rotation,
        checkpoint_metadata=(lambda _trainer: metadata) if rotation is not None else None,
    )
    WindowBatchHook(buffer, sample_generator, device).register(trainer)
    GeneratorHook(loss_generator).register(trainer)
    lr_hook = LRSchedulerHook(
        make_lr_schedule(
            optimizer, kind=lr_schedule, warmup_steps=warmup_steps, total_steps=total_steps
        ),
        interval="optim",
    )
    lr_hook.register(trainer)
    EMAHook(policy, ema).register(trainer)
    ProgressLogHook(batch_size).register(trainer)
    distributed = torch.distributed.is_available() and torch.distributed.is_initialized()
    if distributed and torch.distributed.get_world_size() > 1:
        CollectiveStopHook(trainer).register(trainer)
    if snapshot_dir is not None:
        EvaluationHook(
            trainer,
            ema,
            snapshot_dir,
            interval=eval_interval,
            total_steps=total_steps,
            evaluate=evaluate,
            info=metadata,
        ).register(trainer)
    return trainer
