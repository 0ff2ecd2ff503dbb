"""Exponential moving average of weights with Diffusion Policy's warm-up decay schedule."""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn.modules.batchnorm import _BatchNorm
from torch.optim.swa_utils import AveragedModel


def ema_decay(
    num_updates: int,
    *,
    inv_gamma: float = 1.0,
    power: float = 0.75,
    min_value: float = 0.0,
    max_value: float = 0.9999,
    update_after_step: int = 0,
) -> float:
    """Decay used by Diffusion Policy's ``EMAModel`` for the update after ``num_updates`` updates.

    ``step = max(0, num_updates - update_after_step - 1)``; the decay is 0 for ``step == 0`` and
    otherwise ``clip(1 - (1 + step / inv_gamma) ** -power, min_value, max_value)``. The ``- 1``
    reproduces DP's counter, so the first two updates both copy the weights.

    Args:
        num_updates: Updates done so far (0 for the first update).
        inv_gamma: Inverse multiplicative factor of the warm-up (in updates).
        power: Warm-up exponent (DP's config: 0.75).
        min_value: Lower clip of the decay.
        max_value: Upper clip of the decay.
        update_after_step: Updates that only copy before averaging starts.

    Returns:
        The decay in ``[0, max_value]``.
    """
    step = max(0, num_updates - update_after_step - 1)
    if step <= 0:
        return 0.0
    value = 1 - (1 + step / inv_gamma) ** -power
    return max(min_value, min(value, max_value))


class EMAModel(AveragedModel):
    """``AveragedModel`` whose EMA decay follows :func:`ema_decay` of its update count.

    ``update(model)`` averages trainable parameters with the scheduled decay, copies parameters
    that do not require grad and those of batch-norm layers (as DP does), and copies all buffers
    (e.g. a normalizer's statistics). ``n_averaged`` is a buffer, so ``state_dict`` round trips
    resume the schedule. The copy's parameters do not require grad. Call it as the model:
    ``ema(x) == ema.module(x)``.

    Args:
        model: Module to track; deep-copied.
        inv_gamma: See :func:`ema_decay`.
        power: See :func:`ema_decay`.
        min_value: See :func:`ema_decay`.
        max_value: See :func:`ema_decay`.
        update_after_step: See :func:`ema_decay`.
        device: Device of the averaged copy (defaults to the model's).
    """

    def __init__(
        self,
        model: nn.Module,
        *,
        inv_gamma: float = 1.0,
        power: float = 0.75,
        min_value: float = 0.0,
        max_value: float = 0.9999,
        update_after_step: int = 0,
        device: torch.device | str | None = None,
    ) -> None:
        if not inv_gamma > 0:
            raise ValueError(f"inv_gamma must be > 0, got {inv_gamma}")
        if not power > 0:
            raise ValueError(f"power must be > 0, got {power}")
        if not 0 <= min_value <= max_value <= 1:
            raise ValueError(
                f"need 0 <= min_value <= max_value <= 1, got min_value={min_value}, "
                f"max_value={max_value}"
            )
        if isinstance(update_after_step, bool) or not isinstance(update_after_step, int):
            raise TypeError(f"update_after_step must be an int, got {update_after_step!r}")
        if update_after_step < 0:
            raise ValueError(f"update_after_step must be >= 0, got {update_after_step}")
        self.inv_gamma = float(inv_gamma)
        self.power = float(power)
        self.min_value = float(min_value)
        self.max_value = float(max_value)
        self.update_after_step = update_after_step
        super().__init__(model, device=device, multi_avg_fn=self._average, use_buffers=False)
        self.module.requires_grad_(False)

    def decay_at(self, num_updates: int) -> float:
        """Decay that the update after ``num_updates`` updates uses (see :func:`ema_decay`)."""
        return ema_decay(
            num_updates,
            inv_gamma=self.inv_gamma,
            power=self.power,
            min_value=self.min_value,
            max_value=self.max_value,
            update_after_step=self.update_after_step,
        )

    @property
    def num_updates(self) -> int:
        """Number of ``update`` calls so far (restored by ``load_state_dict``)."""
        return int(self.n_averaged.item())

    def _average(self, averaged: list[Tensor], current: list[Tensor], num_averaged: Tensor) -> None:
        weight = 1.0 - self.decay_at(int(num_averaged.item()))
        torch._foreach_lerp_(averaged, current, weight)

    def update(self, model: nn.Module) -> None:
        """Fold ``model``'s current weights into the average.

        Args:
            model: Module with the same parameter and buffer structure as the tracked one.

        Raises:
            ValueError: If the structures differ.
        """
        ema_params = list(self.module.named_parameters())
        model_params = list(model.named_parameters())
        ema_buffers = list(self.module.named_buffers())
        model_buffers = list(model.named_buffers())
        for kind, ours, theirs in (
            ("parameters", ema_params, model_params),
            ("buffers", ema_buffers, model_buffers),
        ):
            ours_spec = [(name, tuple(p.shape)) for name, p in ours]
            theirs_spec = [(name, tuple(p.shape)) for name, p in theirs]
            if ours_spec != theirs_spec:
                raise ValueError(f"model {kind} (names, shapes) differ from the tracked model's")
        self.update_parameters(model)
        with torch.no_grad():
            for ema_module, module in zip(self.module.modules(), model.modules()):
                for ema_p, p in zip(
                    ema_module.parameters(recurse=False), module.parameters(recurse=False)
                ):
                    if isinstance(module, _BatchNorm) or not p.requires_grad:
                        ema_p.copy_(p.detach().to(ema_p.device))
