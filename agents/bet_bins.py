"""BET's action discretisation: k-means bin centres plus a residual offset per action."""

from __future__ import annotations

import torch
from torch import Tensor, nn


def fit_kmeans(points: Tensor, num_bins: int, iters: int, generator: torch.Generator) -> Tensor:
    """Lloyd's k-means with centres initialised on distinct random points.

    A bin left empty by an iteration is moved onto a random point (as minGPT's/BET's k-means).

    Args:
        points: ``(N, A)`` samples (normalized actions).
        num_bins: K, the number of centres (at most the number of distinct points).
        iters: Assignment/update rounds.
        generator: RNG of the initialisation and of empty-bin restarts.

    Returns:
        ``(K, A)`` centres, same dtype as ``points``.

    Raises:
        ValueError: Fewer distinct points than ``num_bins``.
    """
    distinct = torch.unique(points, dim=0)
    if distinct.shape[0] < num_bins:
        raise ValueError(
            f"bet.num_bins={num_bins} exceeds the {distinct.shape[0]} distinct actions of the "
            f"training data ({points.shape[0]} samples): use at most {distinct.shape[0]} bins"
        )
    centres = distinct[torch.randperm(distinct.shape[0], generator=generator)[:num_bins]].clone()
    for _ in range(iters):
        assignment = torch.cdist(points, centres).argmin(dim=1)
        counts = torch.bincount(assignment, minlength=num_bins)
        sums = torch.zeros_like(centres).index_add_(0, assignment, points)
        empty = counts == 0
        centres = torch.where(empty[:, None], centres, sums / counts.clamp(min=1)[:, None])
        if empty.any():
            restart = torch.randint(points.shape[0], (int(empty.sum()),), generator=generator)
            centres[empty] = points[restart]
    return centres


class ActionBins(nn.Module):
    """K bin centres in normalized action space: ``action = centres[bin] + offset``.

    The centres are a buffer, so they are saved with the policy and copied by its EMA.

    Args:
        num_bins: K.
        action_dim: A.
    """

    centres: Tensor

    def __init__(self, num_bins: int, action_dim: int) -> None:
        super().__init__()
        self.register_buffer("centres", torch.zeros(num_bins, action_dim))
        self.register_buffer("fitted", torch.tensor(False))

    def fit(self, actions: Tensor, iters: int, generator: torch.Generator) -> None:
        """Fit the centres on ``(N, A)`` normalized actions (see :func:`fit_kmeans`)."""
        num_bins = self.centres.shape[0]
        centres = fit_kmeans(actions.to(self.centres.dtype), num_bins, iters, generator)
        self.centres.copy_(centres)
        self.fitted.fill_(True)

    def encode(self, actions: Tensor) -> tuple[Tensor, Tensor]:
        """Nearest bin and residual of each action.

        Args:
            actions: ``(..., A)`` normalized actions.

        Returns:
            ``(bins (...) int64, offsets (..., A))`` with ``centres[bins] + offsets == actions``.
        """
        flat = actions.reshape(-1, actions.shape[-1])
        bins = torch.cdist(flat, self.centres.to(flat.dtype)).argmin(dim=1)
        offsets = flat - self.centres.to(flat.dtype)[bins]
        return bins.reshape(actions.shape[:-1]), offsets.reshape(actions.shape)

    def decode(self, bins: Tensor, offsets: Tensor) -> Tensor:
        """``centres[bins] + offsets``: ``bins (...)``, ``offsets (..., A)`` -> ``(..., A)``."""
        return self.centres.to(offsets.dtype)[bins] + offsets
