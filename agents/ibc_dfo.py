"""Derivative-free optimisation of an energy (IBC's inference): resample, perturb, shrink."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

#: ``logits(candidates (B, N, D)) -> (B, N)``: higher means more likely (negative energy).
LogitFn = Callable[[Tensor], Tensor]


def dfo_argmax(
    logits_fn: LogitFn,
    low: Tensor,
    high: Tensor,
    *,
    batch: int,
    samples: int,
    iters: int,
    noise_scale: float,
    noise_shrink: float,
    generator: torch.Generator | None = None,
) -> Tensor:
    """The candidate of highest logit after ``iters`` rounds of resampling with shrinking noise.

    Candidates start uniform in ``[low, high]``; each round draws ``samples`` of them with
    replacement in proportion to ``softmax(logits)``, adds ``N(0, sigma^2)`` noise, clips to the
    bounds and shrinks ``sigma *= noise_shrink`` (IBC's ``DerivativeFreeOptimizer``). The result
    is the best-scored candidate of the final population.

    Args:
        logits_fn: Scores a ``(B, N, D)`` population.
        low: ``(D,)`` lower bounds.
        high: ``(D,)`` upper bounds.
        batch: B, independent problems.
        samples: N, population size.
        iters: Resampling rounds (0: best of the uniform draw).
        noise_scale: Std of the first round's noise.
        noise_shrink: Factor on the std after each round.
        generator: RNG of the draws (``None``: the global one).

    Returns:
        ``(B, D)`` optimised candidates.
    """
    dims = low.shape[0]
    shape = (batch, samples, dims)
    uniform = torch.rand(shape, generator=generator, device=low.device, dtype=low.dtype)
    candidates = low + (high - low) * uniform
    rows = torch.arange(batch, device=low.device)[:, None]
    sigma = noise_scale
    for _ in range(iters):
        probs = torch.softmax(logits_fn(candidates), dim=-1)
        chosen = torch.multinomial(probs, samples, replacement=True, generator=generator)
        noise = torch.randn(shape, generator=generator, device=low.device, dtype=low.dtype)
        candidates = torch.clamp(candidates[rows, chosen] + sigma * noise, low, high)
        sigma *= noise_shrink
    best = logits_fn(candidates).argmax(dim=-1)
    return candidates[rows[:, 0], best]
