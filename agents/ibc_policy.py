"""The Implicit BC policy: normalizer + energy MLP + derivative-free optimisation, env units."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from kan_policy.agents.chunk_config import (
    check_last_dim,
    check_obs_history,
    replace_sampling_fields,
    sampling_generator,
)
from kan_policy.agents.ibc_config import IBCPolicyConfig
from kan_policy.agents.ibc_dfo import dfo_argmax
from kan_policy.agents.ibc_loss import IBCInfoNCELoss
from kan_policy.agents.normalizer import LinearNormalizer
from kan_policy.modules.energy_mlp import EnergyMLP
from kan_policy.modules.group_kan import GroupKAN
from kan_policy.modules.group_rational import rational_param_groups

OBSERVATION = "observation"
ACTION = "action"


class IBCPolicy(nn.Module):
    """Implicit BC over action chunks (``ibc``; ``ibc_groupkan`` has a Group-KAN output layer).

    The energy MLP scores a flattened (observation history, executed chunk) pair; the chunk
    executed is the DFO's best candidate within the dataset's action bounds
    (:func:`~kan_policy.agents.ibc_dfo.dfo_argmax`). IBC predicts only the executed actions, so
    ``action_pred`` (``H = To - 1 + Ta`` steps) holds NaN for the To - 1 past steps and the chunk
    after them.

    Implements :class:`~kan_policy.agents.chunked_policy.ChunkedPolicy` (policy type ``"ibc"``).

    Args:
        config: The policy's config.
    """

    POLICY_TYPE: ClassVar[str] = "ibc"
    #: Inference-only settings :meth:`with_sampling_overrides` may change.
    SAMPLING_FIELDS: ClassVar[tuple[str, ...]] = (
        "dfo_samples",
        "dfo_iters",
        "dfo_noise_scale",
        "dfo_noise_shrink",
    )

    def __init__(self, config: IBCPolicyConfig) -> None:
        super().__init__()
        self.config = config
        network = config.network()
        head_builder = None
        if config.head == "group_kan":  # KAT's Group-KAN block in place of the final Linear
            head_builder = lambda width: GroupKAN(width, width, 1)  # noqa: E731
        self.energy = EnergyMLP(
            config.n_obs_steps * config.obs_dim,
            config.n_action_steps * config.action_dim,
            head_builder=head_builder,
            **network,
        )
        self.normalizer = LinearNormalizer()
        self.generator: torch.Generator | None = None

    def fit_normalizer(self, observation: Tensor, action: Tensor) -> None:
        """Fit the min-max normalizer (whose action limits are the DFO's and negatives' bounds).

        Args:
            observation: ``(N, Do)`` observations in env units.
            action: ``(N, A)`` actions in env units.

        Raises:
            ValueError: Wrong sizes, or an action dimension that is constant in the data
                (uniform counter-examples need a range); nothing is fitted then.
        """
        check_last_dim("observation", observation, self.config.obs_dim)
        check_last_dim("action", action, self.config.action_dim)
        probe = LinearNormalizer(range_eps=self.normalizer.range_eps).fit({ACTION: action})
        stats = probe.input_stats(ACTION)
        constant = ((stats["max"] - stats["min"]) < probe.range_eps).nonzero().flatten().tolist()
        if constant:
            values = [float(stats["min"][i]) for i in constant]
            raise ValueError(
                f"IBC needs a range on every action dimension, but dimension(s) {constant} are "
                f"constant in the dataset (values {values}): the uniform counter-examples and "
                "the DFO bounds would be degenerate; drop those dimensions from the task's actions"
            )
        self.normalizer.fit({OBSERVATION: observation, ACTION: action})

    def chunk_bounds(self) -> tuple[Tensor, Tensor]:
        """Normalized ``(low, high)`` of a flattened chunk ``(Ta * A,)`` (the dataset's limits)."""
        stats = self.normalizer.input_stats(ACTION)
        low = self.normalizer.normalize(ACTION, stats["min"].float())
        high = self.normalizer.normalize(ACTION, stats["max"].float())
        steps = self.config.n_action_steps
        return low.repeat(steps), high.repeat(steps)

    def set_sampling_seed(self, seed: int | None) -> None:
        """Seed the DFO's draws (``None``: the global RNG)."""
        self.generator = sampling_generator(self, seed)

    def make_loss(self, *, generator: torch.Generator | None, mask_padding: bool) -> IBCInfoNCELoss:
        """InfoNCE with uniform counter-examples drawn from ``generator``."""
        return IBCInfoNCELoss(self, generator=generator, mask_padding=mask_padding)

    def optim_groups(self, weight_decay: float) -> list[dict[str, Any]]:
        """All weights decayed (Diffusion Policy's IBC), rational coefficients of a head not."""
        return rational_param_groups(self, weight_decay)

    def sampling_settings(self) -> Mapping[str, Any]:
        """The DFO's population, rounds and noise schedule."""
        return {f: getattr(self.config, f) for f in self.SAMPLING_FIELDS}

    def with_sampling_overrides(self, **overrides: Any) -> None:
        """Change DFO settings (validated by the config).

        Raises:
            ValueError: Another setting, or an invalid value.
        """
        self.config = replace_sampling_fields(self.config, self.SAMPLING_FIELDS, "IBC", overrides)

    @torch.no_grad()
    def forward(self, obs_history: Tensor) -> tuple[Tensor, Tensor]:
        """Optimise the executed chunk.

        Args:
            obs_history: ``(*B, To, Do)`` last To observations (oldest first), env units.

        Returns:
            ``(action_pred (*B, H, A), action_chunk (*B, Ta, A))`` in env units;
            ``action_pred[..., :To-1, :]`` is NaN (not predicted).
        """
        cfg = self.config
        check_obs_history(cfg, obs_history)
        if ACTION not in self.normalizer:
            raise RuntimeError("the normalizer is not fitted: call fit_normalizer or load a state")
        batch_shape = obs_history.shape[:-2]
        dtype = next(self.parameters()).dtype
        nobs = self.normalizer.normalize(
            OBSERVATION, obs_history.reshape(-1, *obs_history.shape[-2:])
        ).to(dtype)
        context = nobs.flatten(1)
        low, high = (bound.to(dtype) for bound in self.chunk_bounds())
        best = dfo_argmax(
            lambda candidates: self.energy(context, candidates),
            low,
            high,
            batch=context.shape[0],
            samples=cfg.dfo_samples,
            iters=cfg.dfo_iters,
            noise_scale=cfg.dfo_noise_scale,
            noise_shrink=cfg.dfo_noise_shrink,
            generator=self.generator,
        )
        chunk = self.normalizer.unnormalize(ACTION, best.unflatten(-1, (cfg.n_action_steps, -1)))
        past = chunk.new_full((chunk.shape[0], cfg.n_obs_steps - 1, cfg.action_dim), float("nan"))
        action_pred = torch.cat([past, chunk], dim=1)
        action_pred = action_pred.reshape(*batch_shape, cfg.horizon, cfg.action_dim)
        return action_pred, action_pred[..., cfg.n_obs_steps - 1 :, :]
