"""An MLP that scores (observation history, action sequence) pairs (IBC's energy model)."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn

#: ``head_builder(hidden_width)`` returns a module ``(..., hidden_width) -> (..., 1)``.
EnergyHeadBuilder = Callable[[int], nn.Module]


class EnergyMLP(nn.Module):
    """``head(MLP([obs.flatten(), action.flatten()]))``: one scalar per candidate action sequence.

    Diffusion Policy's IBC energy network: ``n_layers`` times ``Linear -> ReLU -> Dropout``, then
    the head (default ``Linear(hidden, 1)``). The output is a logit, i.e. the *negative* energy:
    higher means more likely.

    Args:
        obs_features: Flattened observation history size ``To * Do``.
        action_features: Flattened action sequence size ``Ta * A``.
        hidden: Width of every hidden layer.
        n_layers: Hidden layers.
        dropout: Dropout after each hidden activation.
        head_builder: Builds the head from the hidden width; default ``nn.Linear(hidden, 1)``.

    Shapes:
        ``obs (B, To*Do)``, ``actions (B, N, Ta*A)`` -> logits ``(B, N)``.
    """

    def __init__(
        self,
        obs_features: int,
        action_features: int,
        *,
        hidden: int = 1024,
        n_layers: int = 4,
        dropout: float = 0.1,
        head_builder: EnergyHeadBuilder | None = None,
    ) -> None:
        super().__init__()
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {dropout!r}")
        self.obs_features, self.action_features = obs_features, action_features
        layers: list[nn.Module] = []
        width = obs_features + action_features
        for _ in range(n_layers):
            layers += [nn.Linear(width, hidden), nn.ReLU(), nn.Dropout(dropout)]
            width = hidden
        self.trunk = nn.Sequential(*layers)
        self.head = head_builder(hidden) if head_builder is not None else nn.Linear(hidden, 1)

    def forward(self, obs: Tensor, actions: Tensor) -> Tensor:
        """Score ``N`` candidate action sequences per observation history.

        Args:
            obs: ``(B, To*Do)`` flattened normalized observations.
            actions: ``(B, N, Ta*A)`` flattened normalized candidates.

        Returns:
            ``(B, N)`` logits (negative energies).
        """
        if obs.ndim != 2 or obs.shape[-1] != self.obs_features:
            raise ValueError(f"obs must be (B, {self.obs_features}), got {tuple(obs.shape)}")
        if actions.ndim != 3 or actions.shape[::2] != (obs.shape[0], self.action_features):
            raise ValueError(
                f"actions must be (B={obs.shape[0]}, N, {self.action_features}), "
                f"got {tuple(actions.shape)}"
            )
        context = obs.unsqueeze(1).expand(-1, actions.shape[1], -1)
        return self.head(self.trunk(torch.cat([context, actions], dim=-1)))[..., 0]
