"""The stateful diffusion policy: normalizer + denoiser + noise scheduler, in environment units."""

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
from kan_policy.agents.diffusion_loss import DiffusionChunkLoss
from kan_policy.agents.noise_scheduler import DiffusionNoiseScheduler
from kan_policy.agents.normalizer import LinearNormalizer
from kan_policy.agents.policy_config import DiffusionPolicyConfig
from kan_policy.modules.denoiser_factory import make_denoiser
from kan_policy.modules.lazy_compile import LazyCompiled

OBSERVATION = "observation"
ACTION = "action"


class DiffusionPolicy(nn.Module):
    """Diffusion Policy over action chunks (DP-C, KP-C, DP-T, KP-T and ablations by name).

    The model maths live in the denoiser (``kan_policy.modules``); this wrapper owns what makes it
    a policy: the normalizer fitted on the demonstrations, the noise schedule, the sampler and the
    slicing of the executed actions ``a[To-1 : To-1+Ta]`` (Diffusion Policy's convention).

    Implements :class:`~kan_policy.agents.chunked_policy.ChunkedPolicy` (policy type
    ``"diffusion"``).

    Args:
        config: The policy's config; the denoiser is built from ``config.denoiser`` and
            ``config.preset``.
    """

    POLICY_TYPE: ClassVar[str] = "diffusion"
    #: Inference-only settings :meth:`with_sampling_overrides` may change.
    SAMPLING_FIELDS: ClassVar[tuple[str, ...]] = ("num_inference_steps", "sampler")

    def __init__(self, config: DiffusionPolicyConfig) -> None:
        super().__init__()
        self.config = config
        self.denoiser = make_denoiser(
            config.denoiser,
            action_dim=config.action_dim,
            obs_dim=config.obs_dim,
            n_obs_steps=config.n_obs_steps,
            horizon=config.horizon,
            preset=config.preset,
            overrides=config.denoiser_overrides,
        )
        self.scheduler = DiffusionNoiseScheduler(
            num_train_timesteps=config.num_train_timesteps,
            prediction_type=config.prediction_type,
        )
        self.normalizer = LinearNormalizer()
        self.generator: torch.Generator | None = None
        self._sampling_denoiser: LazyCompiled | None = None

    def compile_for_inference(self, enabled: bool = True) -> None:
        """Sample through a ``torch.compile``d denoiser (the whole network as one graph).

        Sampling spends most of its time in the per-op overhead of a few hundred small ops per
        denoiser call at batch 1; one compiled graph removes most of it (measured numbers in the
        README). Compilation happens on the first sampled chunk of every new batch size (tens
        of seconds on a CPU; ``dynamic=False``), so enable it for deployment or long
        evaluations, not for short ones. Training (:meth:`denoise`) stays eager. Honours
        ``KAN_POLICY_COMPILE=0`` and falls back to eager, with a warning, if the compiler fails.

        Args:
            enabled: ``False`` returns to eager sampling.
        """
        self._sampling_denoiser = (
            LazyCompiled(self.denoiser.forward, dynamic=False) if enabled else None
        )

    @property
    def compiled_for_inference(self) -> bool:
        """Whether :meth:`compile_for_inference` is on."""
        return self._sampling_denoiser is not None

    def fit_normalizer(self, observation: Tensor, action: Tensor) -> None:
        """Fit the min-max normalizer on demonstration frames.

        Args:
            observation: ``(N, Do)`` observations in env units.
            action: ``(N, A)`` actions in env units.
        """
        check_last_dim("observation", observation, self.config.obs_dim)
        check_last_dim("action", action, self.config.action_dim)
        self.normalizer.fit({OBSERVATION: observation, ACTION: action})

    def set_sampling_seed(self, seed: int | None) -> None:
        """Seed the sampling noise (``None``: draw from the global RNG)."""
        self.generator = sampling_generator(self, seed)

    def make_loss(
        self, *, generator: torch.Generator | None, mask_padding: bool
    ) -> DiffusionChunkLoss:
        """The chunk denoising loss of ``config.prediction_type`` (a TorchRL ``LossModule``)."""
        return DiffusionChunkLoss(
            self,
            n_obs_steps=self.config.n_obs_steps,
            generator=generator,
            mask_padding=mask_padding,
        )

    def optim_groups(self, weight_decay: float) -> list[dict[str, Any]]:
        """The denoiser's own AdamW groups if it defines them (transformers), else one group."""
        groups_fn = getattr(self.denoiser, "optim_groups", None)
        if callable(groups_fn):
            return groups_fn(weight_decay)
        return [{"params": [p for p in self.parameters() if p.requires_grad]}]

    def sampling_settings(self) -> Mapping[str, Any]:
        """Sampler and denoising steps (plus ``compiled_for_inference`` when it is on)."""
        settings: dict[str, Any] = {f: getattr(self.config, f) for f in self.SAMPLING_FIELDS}
        if self.compiled_for_inference:  # absent = eager, as in older evaluation manifests
            settings["compiled_for_inference"] = True
        return settings

    def with_sampling_overrides(self, **overrides: Any) -> None:
        """Change ``num_inference_steps`` or ``sampler`` (validated by the config).

        Raises:
            ValueError: Another setting, or an invalid value.
        """
        self.config = replace_sampling_fields(
            self.config, self.SAMPLING_FIELDS, "diffusion", overrides
        )

    def denoise(self, noisy_action: Tensor, timestep: Tensor, nobs: Tensor) -> Tensor:
        """Denoiser output for normalized noisy chunks (noise, x0 or v: ``config.prediction_type``).

        Args:
            noisy_action: ``(B, H, A)`` normalized noisy actions.
            timestep: ``(B,)`` diffusion steps.
            nobs: ``(B, To, Do)`` normalized observations.

        Returns:
            ``(B, H, A)`` prediction in normalized action units.
        """
        return self.denoiser(noisy_action, timestep, nobs)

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
        if ACTION not in self.normalizer:
            raise RuntimeError("the normalizer is not fitted: call fit_normalizer or load a state")
        batch_shape = obs_history.shape[:-2]
        nobs = self.normalizer.normalize(
            OBSERVATION, obs_history.reshape(-1, *obs_history.shape[-2:])
        )
        nobs = nobs.to(next(self.parameters()).dtype)

        denoiser = self.denoiser if self._sampling_denoiser is None else self._sampling_denoiser

        def denoise_fn(sample: Tensor, t: Tensor) -> Tensor:
            return denoiser(sample, t, nobs)

        naction = self.scheduler.sample(
            denoise_fn,
            (nobs.shape[0], cfg.horizon, cfg.action_dim),
            num_inference_steps=cfg.num_inference_steps,
            sampler=cfg.sampler,
            generator=self.generator,
            device=nobs.device,
            dtype=nobs.dtype,
        )
        action_pred = self.normalizer.unnormalize(ACTION, naction)
        action_pred = action_pred.reshape(*batch_shape, cfg.horizon, cfg.action_dim)
        start = cfg.n_obs_steps - 1
        return action_pred, action_pred[..., start : start + cfg.n_action_steps, :]
