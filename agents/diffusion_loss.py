"""Noise-prediction loss over action chunks (KAN Policy eq. 2) as a TorchRL ``LossModule``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.objectives import LossModule

from kan_policy.agents.noise_scheduler import DiffusionNoiseScheduler
from kan_policy.agents.normalizer import LinearNormalizer

REDUCTIONS = ("mean", "sum")


@runtime_checkable
class ChunkDenoisingModel(Protocol):
    """What :class:`DiffusionChunkLoss` needs from a policy module.

    Attributes:
        scheduler: Noise schedule; its ``prediction_type`` sets the regression target.
        normalizer: Fitted normalizer, or ``None`` when batches are already normalized.
    """

    scheduler: DiffusionNoiseScheduler
    normalizer: LinearNormalizer | None

    def denoiser(self, sample: Tensor, t: Tensor, obs: Tensor) -> Tensor:
        """Predict the target from ``sample [B, H, A]``, ``t [B]`` int64, ``obs [B, To, Do]``."""
        ...


class DiffusionChunkLoss(LossModule):
    """``|| target - denoiser(add_noise(a0, eps, t), t, o) ||^2`` over ``[B, H, A]`` action chunks.

    One timestep ``t ~ U{0..N-1}`` and one noise chunk ``eps ~ N(0, I)`` per sample, drawn from
    ``generator`` (global RNG when ``None``). Actions and the first ``n_obs_steps`` observations
    are normalized through ``policy.normalizer`` when it is not ``None``. With ``mask_padding``
    and an ``is_pad [B, H]`` entry, padded steps are excluded and the mean runs over valid
    elements only (Diffusion Policy itself trains on padded steps: set ``mask_padding=False`` to
    match it).

    Args:
        policy: Module satisfying :class:`ChunkDenoisingModel` (registered as a submodule, so the
            loss module's parameters are the policy's).
        n_obs_steps: Observation history ``To`` given to the denoiser.
        generator: RNG for ``t`` and the noise.
        reduction: ``"mean"`` (over valid elements) or ``"sum"``.
        mask_padding: Whether to honour the ``is_pad`` entry.
        observation_field: Normalizer field of the observations.
        action_field: Normalizer field of the actions.

    Returns from ``forward``: ``TensorDict({"loss_diffusion": scalar}, batch_size=[])``.
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys.

        Attributes:
            action: Clean action windows ``[B, H, A]``.
            observation: Observation windows ``[B, H_obs >= To, Do]``.
            is_pad: Optional padding mask ``[B, H]`` (``True`` = padded step).
        """

        action: NestedKey = "action"
        observation: NestedKey = "observation"
        is_pad: NestedKey = "is_pad"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ("loss_diffusion",)

    def __init__(
        self,
        policy: nn.Module,
        *,
        n_obs_steps: int,
        generator: torch.Generator | None = None,
        reduction: str = "mean",
        mask_padding: bool = True,
        observation_field: str = "observation",
        action_field: str = "action",
    ) -> None:
        super().__init__()
        if not isinstance(policy, nn.Module) or not isinstance(policy, ChunkDenoisingModel):
            raise TypeError(
                "policy must be an nn.Module with denoiser(sample, t, obs), scheduler and "
                f"normalizer attributes, got {type(policy).__name__}"
            )
        if not isinstance(policy.scheduler, DiffusionNoiseScheduler):
            raise TypeError(
                f"policy.scheduler must be a DiffusionNoiseScheduler, got "
                f"{type(policy.scheduler).__name__}"
            )
        if policy.normalizer is not None and not isinstance(policy.normalizer, LinearNormalizer):
            raise TypeError(
                f"policy.normalizer must be a LinearNormalizer or None, got "
                f"{type(policy.normalizer).__name__}"
            )
        if isinstance(n_obs_steps, bool) or not isinstance(n_obs_steps, int) or n_obs_steps < 1:
            raise ValueError(f"n_obs_steps must be an int >= 1, got {n_obs_steps!r}")
        if reduction not in REDUCTIONS:
            raise ValueError(f"reduction must be one of {REDUCTIONS}, got {reduction!r}")
        self.policy = policy
        self.n_obs_steps = n_obs_steps
        self.generator = generator
        self.reduction = reduction
        self.mask_padding = bool(mask_padding)
        self.observation_field = observation_field
        self.action_field = action_field

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self) -> list[NestedKey]:
        """Keys read from the input tensordict."""
        keys = [self.tensor_keys.action, self.tensor_keys.observation]
        return [*keys, self.tensor_keys.is_pad] if self.mask_padding else keys

    def _read_inputs(self, tensordict: TensorDictBase) -> tuple[Tensor, Tensor, Tensor | None]:
        action = tensordict.get(self.tensor_keys.action)
        obs = tensordict.get(self.tensor_keys.observation)
        if action.ndim != 3 or not action.is_floating_point():
            raise ValueError(
                f"{self.tensor_keys.action!r} must be a float tensor [B, H, A], got "
                f"{action.dtype} {tuple(action.shape)}"
            )
        batch, horizon, _ = action.shape
        if obs.ndim != 3 or obs.shape[0] != batch or obs.shape[1] < self.n_obs_steps:
            raise ValueError(
                f"{self.tensor_keys.observation!r} must be [B={batch}, >= n_obs_steps="
                f"{self.n_obs_steps}, Do], got {tuple(obs.shape)}"
            )
        is_pad = tensordict.get(self.tensor_keys.is_pad, None) if self.mask_padding else None
        if is_pad is not None and (is_pad.dtype != torch.bool or is_pad.shape != (batch, horizon)):
            raise ValueError(
                f"{self.tensor_keys.is_pad!r} must be a bool tensor [B, H] = [{batch}, {horizon}], "
                f"got {is_pad.dtype} {tuple(is_pad.shape)}"
            )
        return action, obs[:, : self.n_obs_steps], is_pad

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Compute the loss of one batch of windows.

        Args:
            tensordict: Batch ``[B]`` or ``[B, H]`` holding the ``tensor_keys`` entries.

        Returns:
            TensorDict with the scalar ``"loss_diffusion"``.
        """
        action, obs, is_pad = self._read_inputs(tensordict)
        normalizer = self.policy.normalizer
        if normalizer is not None:
            action = normalizer.normalize(self.action_field, action)
            obs = normalizer.normalize(self.observation_field, obs)
        scheduler = self.policy.scheduler
        t = scheduler.sample_timesteps(action.shape[0], self.generator, device=action.device)
        noise = scheduler.sample_noise(
            action.shape, generator=self.generator, device=action.device, dtype=action.dtype
        )
        prediction = self.policy.denoiser(scheduler.add_noise(action, noise, t), t, obs)
        if prediction.shape != action.shape:
            raise ValueError(
                f"denoiser output shape {tuple(prediction.shape)} != action shape "
                f"{tuple(action.shape)}"
            )
        error = (prediction - scheduler.training_target(action, noise, t)).square()
        if is_pad is None:
            loss = error.mean() if self.reduction == "mean" else error.sum()
        else:
            valid = (~is_pad).unsqueeze(-1).to(error.dtype)
            loss = (error * valid).sum()
            if self.reduction == "mean":
                # All-padded batches give 0 rather than NaN.
                loss = loss / (valid.sum() * error.shape[-1]).clamp(min=1)
        return TensorDict({"loss_diffusion": loss}, batch_size=[])
