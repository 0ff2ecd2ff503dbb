"""The Behavior Transformer policy: normalizer + k-means bins + causal transformer, env units."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from kan_policy.agents.bet_bins import ActionBins
from kan_policy.agents.bet_config import BETPolicyConfig
from kan_policy.agents.bet_loss import BETLoss
from kan_policy.agents.chunk_config import (
    check_last_dim,
    check_obs_history,
    replace_sampling_fields,
    sampling_generator,
)
from kan_policy.agents.normalizer import LinearNormalizer
from kan_policy.modules.causal_transformer import CausalTransformer
from kan_policy.modules.group_kan import GroupKAN

OBSERVATION = "observation"
ACTION = "action"
#: What the observation tokens after the first To hold: outside the normalized range [-1, 1],
#: so the transformer can tell them from observations (Diffusion Policy's BET uses -2).
MASKED_OBSERVATION = -2.0
#: Seed of the k-means initialisation: the bins depend on the demonstrations only.
KMEANS_SEED = 0


class BETPolicy(nn.Module):
    """BET over action chunks (``bet``; ``bet_groupkan`` has a Group-KAN output layer).

    A causal transformer reads H observation tokens (the To observations, then
    :data:`MASKED_OBSERVATION` tokens) and predicts for every step ``t`` bin logits ``(K,)``
    and one offset per bin ``(K, A)``; the action of step ``t`` is a bin drawn from
    ``softmax(logits / temperature)`` plus that bin's offset, in normalized units. The executed
    chunk is ``a[To-1 : To-1+Ta]`` (the protocol's convention). :meth:`fit_normalizer` also
    fits the k-means bins on the normalized demonstration actions.

    Implements :class:`~kan_policy.agents.chunked_policy.ChunkedPolicy` (policy type ``"bet"``).

    Args:
        config: The policy's config.
    """

    POLICY_TYPE: ClassVar[str] = "bet"
    #: Inference-only settings :meth:`with_sampling_overrides` may change.
    SAMPLING_FIELDS: ClassVar[tuple[str, ...]] = ("temperature",)

    def __init__(self, config: BETPolicyConfig) -> None:
        super().__init__()
        self.config = config
        network = config.network()
        head_builder = None
        if config.head == "group_kan":  # KAT's Group-KAN block in place of the final Linear
            head_builder = lambda width, out: GroupKAN(width, width, out)  # noqa: E731
        self.transformer = CausalTransformer(
            config.obs_dim,
            config.num_bins * (1 + config.action_dim),
            block_size=config.horizon,
            head_builder=head_builder,
            **network,
        )
        self.normalizer = LinearNormalizer()
        self.bins = ActionBins(config.num_bins, config.action_dim)
        self.generator: torch.Generator | None = None

    def fit_normalizer(self, observation: Tensor, action: Tensor) -> None:
        """Fit the min-max normalizer and the k-means bins on demonstration frames.

        Args:
            observation: ``(N, Do)`` observations in env units.
            action: ``(N, A)`` actions in env units.

        Raises:
            ValueError: Wrong sizes, or fewer distinct actions than ``num_bins``.
        """
        check_last_dim("observation", observation, self.config.obs_dim)
        check_last_dim("action", action, self.config.action_dim)
        self.normalizer.fit({OBSERVATION: observation, ACTION: action})
        generator = torch.Generator().manual_seed(KMEANS_SEED)
        naction = self.normalizer.normalize(ACTION, action.float()).cpu()
        self.bins.fit(naction, self.config.kmeans_iters, generator)

    def set_sampling_seed(self, seed: int | None) -> None:
        """Seed the bin sampling (``None``: draw from the global RNG)."""
        self.generator = sampling_generator(self, seed)

    def make_loss(self, *, generator: torch.Generator | None, mask_padding: bool) -> BETLoss:
        """Focal bin loss + offset loss (deterministic given the batch: ``generator`` unused)."""
        return BETLoss(self, mask_padding=mask_padding)

    def optim_groups(self, weight_decay: float) -> list[dict[str, Any]]:
        """AdamW groups as minGPT: Linear weights decayed; biases, norms, rationals not."""
        return self.transformer.optim_groups(weight_decay)

    def sampling_settings(self) -> Mapping[str, Any]:
        """The bin-sampling temperature."""
        return {f: getattr(self.config, f) for f in self.SAMPLING_FIELDS}

    def with_sampling_overrides(self, **overrides: Any) -> None:
        """Change ``temperature`` (validated by the config).

        Raises:
            ValueError: Another setting, or an invalid value.
        """
        self.config = replace_sampling_fields(self.config, self.SAMPLING_FIELDS, "BET", overrides)

    def predict_bins(self, nobs: Tensor) -> tuple[Tensor, Tensor]:
        """Bin logits and per-bin offsets of every step from normalized observations.

        Args:
            nobs: ``(B, To, Do)`` normalized observations.

        Returns:
            ``(logits (B, H, K), offsets (B, H, K, A))``, normalized action units.
        """
        cfg = self.config
        tokens = nobs.new_full((nobs.shape[0], cfg.horizon, cfg.obs_dim), MASKED_OBSERVATION)
        tokens[:, : cfg.n_obs_steps] = nobs
        output = self.transformer(tokens)
        logits, offsets = output.split([cfg.num_bins, cfg.num_bins * cfg.action_dim], dim=-1)
        return logits, offsets.unflatten(-1, (cfg.num_bins, cfg.action_dim))

    @torch.no_grad()
    def forward(self, obs_history: Tensor) -> tuple[Tensor, Tensor]:
        """Sample an action chunk.

        Args:
            obs_history: ``(*B, To, Do)`` last To observations (oldest first), env units.

        Returns:
            ``(action_pred (*B, H, A), action_chunk (*B, Ta, A))`` in env units, where
            ``action_chunk = action_pred[..., To-1 : To-1+Ta, :]`` is what gets executed.
        """
        cfg = self.config
        check_obs_history(cfg, obs_history)
        if not bool(self.bins.fitted):
            raise RuntimeError("the normalizer is not fitted: call fit_normalizer or load a state")
        batch_shape = obs_history.shape[:-2]
        nobs = self.normalizer.normalize(
            OBSERVATION, obs_history.reshape(-1, *obs_history.shape[-2:])
        ).to(self.bins.centres.dtype)
        logits, offsets = self.predict_bins(nobs)
        probs = torch.softmax(logits / cfg.temperature, dim=-1)
        bins = torch.multinomial(probs.reshape(-1, cfg.num_bins), 1, generator=self.generator)
        bins = bins.reshape(logits.shape[:-1])
        index = bins[..., None, None].expand(*bins.shape, 1, cfg.action_dim)
        naction = self.bins.decode(bins, offsets.gather(2, index)[:, :, 0])
        action_pred = self.normalizer.unnormalize(ACTION, naction)
        action_pred = action_pred.reshape(*batch_shape, cfg.horizon, cfg.action_dim)
        start = cfg.n_obs_steps - 1
        return action_pred, action_pred[..., start : start + cfg.n_action_steps, :]
