"""The policy protocol: what training, snapshots and the evaluation runner need from a policy.

Every policy family (diffusion today; BET and IBC next) is an ``nn.Module`` that maps an
observation history in env units to a predicted action horizon and the chunk to execute, owns
its normalizer, builds its own training loss and says how its parameters are grouped for the
optimizer. Nothing outside a family's own files names its class: snapshots record
:attr:`ChunkedPolicy.POLICY_TYPE` and load through :mod:`~kan_policy.agents.policy_types`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar, Protocol, runtime_checkable

import torch
from torch import Tensor, nn


@runtime_checkable
class ChunkedPolicyConfig(Protocol):
    """The fields every policy config has (a frozen, validated dataclass per family).

    Attributes:
        variant: Variant name (``kan_policy.agents.variants``), e.g. ``"kp_c"``.
        obs_dim: Observation size Do of one frame.
        action_dim: Action size A of the model (behind an
            :class:`~kan_policy.agents.action_codec_policy.ActionCodecPolicy`, the codec's
            ``model_dim``; the env's is then ``env_action_dim``).
        horizon: Predicted chunk length H (steps at the control rate).
        n_obs_steps: Observation history To.
        n_action_steps: Executed actions Ta per prediction: ``a[To-1 : To-1+Ta]``.
        env_id: The task the policy was trained for (``None``: not bound to one).
    """

    @property
    def variant(self) -> str: ...  # noqa: D102

    obs_dim: int
    action_dim: int
    horizon: int
    n_obs_steps: int
    n_action_steps: int
    env_id: str | None

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible fields (stored in snapshots)."""
        ...


@runtime_checkable
class ChunkedPolicy(Protocol):
    """A policy over action chunks, in environment units.

    ``policy(obs_history)`` with ``obs_history (*B, To, Do)`` returns
    ``(action_pred (*B, H, A), action_chunk (*B, Ta, A))``; ``action_chunk`` is executed open
    loop. Stochastic policies draw their noise from the generator :meth:`set_sampling_seed` sets.
    """

    POLICY_TYPE: ClassVar[str]
    config: ChunkedPolicyConfig

    def __call__(self, obs_history: Tensor) -> tuple[Tensor, Tensor]: ...  # noqa: D102

    def fit_normalizer(self, observation: Tensor, action: Tensor) -> None:
        """Fit the normalizer on ``(N, Do)`` observations and ``(N, A)`` actions (env units)."""
        ...

    def set_sampling_seed(self, seed: int | None) -> None:
        """Seed the sampling noise (``None``: the global RNG)."""
        ...

    def make_loss(self, *, generator: torch.Generator | None, mask_padding: bool) -> nn.Module:
        """The training objective on window batches (a TorchRL ``LossModule``).

        Args:
            generator: RNG of the loss's own randomness (diffusion steps, noise, negatives).
            mask_padding: Exclude the padded steps of a window (its ``is_pad`` entry).
        """
        ...

    def optim_groups(self, weight_decay: float) -> list[dict[str, Any]]:
        """AdamW parameter groups covering every trainable parameter exactly once."""
        ...

    def sampling_settings(self) -> Mapping[str, Any]:
        """JSON-compatible inference settings an evaluation records (e.g. sampler, steps)."""
        ...

    def with_sampling_overrides(self, **overrides: Any) -> None:
        """Change inference-only settings in place (e.g. ``num_inference_steps``).

        Raises:
            ValueError: A setting this policy does not have, or an invalid value.
        """
        ...
