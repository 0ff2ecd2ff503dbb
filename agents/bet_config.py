"""Typed, validated configuration of a Behavior Transformer policy (what a snapshot rebuilds)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from kan_policy.agents.chunk_config import (
    check_chunk_sizes,
    check_positive_int,
    config_from_dict,
    resolve_preset,
)

#: Variant name -> head of the transformer (``"group_kan"``: the final Linear -> ``GroupKAN``).
BET_HEADS: Mapping[str, str] = MappingProxyType({"bet": "linear", "bet_groupkan": "group_kan"})

# Diffusion Policy's BET low-dim network (MinGPT in train_bet_lowdim_workspace.yaml); at ~0.25 M
# parameters it already trains on a CPU, so the cpu preset keeps it.
_DP_BET_NETWORK = {"n_layer": 4, "n_head": 4, "n_embd": 72, "dropout": 0.1}
#: ``BET_PRESETS[preset]``: the transformer's fields (``model.overrides`` may replace them);
#: ``tiny`` trains in milliseconds per step (smoke tests, CI).
BET_PRESETS: Mapping[str, Mapping[str, Any]] = MappingProxyType(
    {
        "paper": MappingProxyType(_DP_BET_NETWORK),
        "cpu": MappingProxyType(_DP_BET_NETWORK),
        "tiny": MappingProxyType({"n_layer": 1, "n_head": 2, "n_embd": 32, "dropout": 0.0}),
    }
)


@dataclass(frozen=True)
class BETPolicyConfig:
    """Everything that defines a BET policy's computation (Shafiullah et al. 2022).

    Actions are discretised into ``num_bins`` k-means bins (fitted on the normalized training
    actions); a causal transformer over the observation history predicts per step a bin
    distribution and one offset per bin; an action is a sampled bin's centre plus its offset.

    Args:
        variant: ``"bet"`` or ``"bet_groupkan"`` (:data:`BET_HEADS`).
        obs_dim: Observation size Do of one frame.
        action_dim: Action size A.
        preset: Network size preset (:data:`BET_PRESETS`): ``"cpu"``, ``"paper"`` or ``"tiny"``.
        horizon: Steps H of the transformer's sequence (block size); observations after the
            first To are masked.
        n_obs_steps: Observation history To.
        n_action_steps: Executed actions Ta per prediction: ``a[To-1 : To-1+Ta]``.
        network_overrides: Fields replacing the preset's (``n_layer``, ``n_head``, ``n_embd``,
            ``dropout``).
        num_bins: k-means bins K (Diffusion Policy: 24).
        kmeans_iters: Lloyd iterations of the bin fit (DP: 50).
        offset_loss_scale: Weight of the offset MSE against the focal loss (DP: 1000).
        focal_loss_gamma: Focal-loss exponent of the bin classification (DP: 2).
        temperature: Softmax temperature of bin sampling (1: the predicted distribution).
        env_id: Environment the policy was trained for.
    """

    variant: str
    obs_dim: int
    action_dim: int
    preset: str = "cpu"
    horizon: int = 3
    n_obs_steps: int = 3
    n_action_steps: int = 1
    network_overrides: Mapping[str, Any] = field(default_factory=dict)
    num_bins: int = 24
    kmeans_iters: int = 50
    offset_loss_scale: float = 1000.0
    focal_loss_gamma: float = 2.0
    temperature: float = 1.0
    env_id: str | None = None

    def __post_init__(self) -> None:
        if self.variant not in BET_HEADS:
            raise ValueError(f"BET variant must be one of {list(BET_HEADS)}, got {self.variant!r}")
        check_chunk_sizes(self)
        object.__setattr__(self, "network_overrides", dict(self.network_overrides))
        network = self.network()  # unknown preset / override keys fail here
        for name in ("n_layer", "n_head", "n_embd"):
            check_positive_int(f"model.overrides.{name}", network[name])
        if network["n_embd"] % network["n_head"]:
            raise ValueError(
                f"n_embd ({network['n_embd']}) must be divisible by n_head ({network['n_head']})"
            )
        if not 0 <= network["dropout"] < 1:
            raise ValueError(f"dropout must be in [0, 1), got {network['dropout']!r}")
        if isinstance(self.num_bins, bool) or not isinstance(self.num_bins, int):
            raise ValueError(f"bet.num_bins must be an integer >= 2, got {self.num_bins!r}")
        if self.num_bins < 2:
            raise ValueError(f"bet.num_bins must be an integer >= 2, got {self.num_bins!r}")
        check_positive_int("bet.kmeans_iters", self.kmeans_iters)
        for name in ("offset_loss_scale", "focal_loss_gamma"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"bet.{name} must be >= 0, got {getattr(self, name)!r}")
        if not self.temperature > 0:
            raise ValueError(f"bet.temperature must be > 0, got {self.temperature!r}")

    def network(self) -> dict[str, Any]:
        """The transformer's fields: the preset's with :attr:`network_overrides` applied."""
        return resolve_preset("bet", BET_PRESETS, self.preset, self.network_overrides)

    @property
    def head(self) -> str:
        """``"linear"`` or ``"group_kan"``: the transformer's output layer."""
        return BET_HEADS[self.variant]

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible representation (stored in snapshots)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BETPolicyConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        return config_from_dict(cls, data)
