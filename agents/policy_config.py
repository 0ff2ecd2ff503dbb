"""Typed, validated configuration of a diffusion policy (what a checkpoint needs to rebuild it)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from kan_policy.agents.chunk_config import check_chunk_sizes, config_from_dict
from kan_policy.agents.noise_scheduler import PREDICTION_TYPES, SAMPLERS


@dataclass(frozen=True)
class DiffusionPolicyConfig:
    """Everything that defines a diffusion policy's computation, independent of training.

    Args:
        denoiser: Variant name, one of ``kan_policy.modules.denoiser_factory.DENOISERS``
            (``dp_c``, ``kp_c``, ``dp_t``, ``kp_t``, ``dp_c_groupkan``, ``dp_t_kanlinear``).
        preset: Size preset of the denoiser, ``"cpu"`` or ``"paper"``.
        obs_dim: Observation size Do of one frame.
        action_dim: Action size A.
        horizon: Predicted chunk length H (steps at the control rate).
        n_obs_steps: Observation history To fed to the denoiser.
        n_action_steps: Executed actions Ta per prediction: ``a[To-1 : To-1+Ta]``.
        num_train_timesteps: Diffusion steps of the training schedule (Diffusion Policy: 100).
        num_inference_steps: Denoising steps at inference (DDIM: 10-16 is enough).
        sampler: ``"ddim"`` (deterministic given the initial noise) or ``"ddpm"``.
        prediction_type: What the denoiser is trained to output: ``"epsilon"`` (the noise,
            Diffusion Policy's default), ``"sample"`` (the clean chunk x0) or ``"v_prediction"``.
        denoiser_overrides: Field overrides of the preset (e.g. ``{"down_dims": [32, 64, 128]}``).
        env_id: Environment the policy was trained for (checked when evaluating a checkpoint).
    """

    denoiser: str
    obs_dim: int
    action_dim: int
    preset: str = "cpu"
    horizon: int = 16
    n_obs_steps: int = 2
    n_action_steps: int = 8
    num_train_timesteps: int = 100
    num_inference_steps: int = 10
    sampler: str = "ddim"
    prediction_type: str = "epsilon"
    denoiser_overrides: Mapping[str, Any] = field(default_factory=dict)
    env_id: str | None = None

    def __post_init__(self) -> None:
        check_chunk_sizes(self)
        if self.sampler not in SAMPLERS:
            raise ValueError(f"sampler must be one of {SAMPLERS}, got {self.sampler!r}")
        if self.prediction_type not in PREDICTION_TYPES:
            raise ValueError(
                f"prediction_type must be one of {PREDICTION_TYPES}, got {self.prediction_type!r}"
            )
        if not 1 <= self.num_inference_steps <= self.num_train_timesteps:
            raise ValueError(
                f"num_inference_steps must be in [1, num_train_timesteps="
                f"{self.num_train_timesteps}], got {self.num_inference_steps}"
            )
        object.__setattr__(self, "denoiser_overrides", dict(self.denoiser_overrides))

    @property
    def variant(self) -> str:
        """The variant name (the denoiser's: a diffusion variant is its denoiser)."""
        return self.denoiser

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible representation (stored in checkpoints)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DiffusionPolicyConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        return config_from_dict(cls, data)
