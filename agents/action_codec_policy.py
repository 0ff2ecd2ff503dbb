"""A chunked policy in env actions around a model that acts in an action codec's representation.

The one place where model actions meet env actions, for every policy family:
:class:`ActionCodecPolicy` encodes the demonstrations' actions before the family's normalizer is
fitted and before its loss (:class:`EncodedActionLoss`), and decodes every predicted chunk.
The wrapped model is an ordinary policy of its family whose ``config.action_dim`` is the codec's
``model_dim``; snapshots store it and the codec
(:mod:`~kan_policy.agents.policy_checkpoint`), so a loaded policy emits env actions.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor, nn
from torchrl.objectives import LossModule

from kan_policy.agents.action_codec import ActionCodec, IdentityCodec
from kan_policy.agents.chunked_policy import ChunkedPolicy, ChunkedPolicyConfig

#: The window batches' action entry (:mod:`~kan_policy.agents.window_sampler`).
ACTION = "action"


class ActionCodecPolicy(nn.Module):
    """``model`` with env actions in and out; implements the policy protocol.

    ``config`` and ``POLICY_TYPE`` are the model's (so ``config.action_dim`` is the model's
    action size, :attr:`env_action_dim` the env's); attributes it lacks are looked up on the
    model (e.g. ``compile_for_inference`` of a diffusion policy).

    Args:
        model: A policy whose ``config.action_dim`` equals ``codec.model_dim``.
        codec: The action representation.

    Raises:
        ValueError: The sizes do not match.
    """

    def __init__(self, model: ChunkedPolicy, codec: ActionCodec) -> None:
        super().__init__()
        if model.config.action_dim != codec.model_dim:
            raise ValueError(
                f"the model acts in {model.config.action_dim}-D actions, but the codec "
                f"{codec.to_dict()} makes {codec.model_dim}-D ones"
            )
        self.model = model
        self.action_codec = codec

    def __getattr__(self, name: str) -> Any:
        try:
            return super().__getattr__(name)
        except AttributeError:
            return getattr(super().__getattr__("model"), name)

    @property
    def POLICY_TYPE(self) -> str:  # noqa: N802 (the protocol's name)
        """The model's family."""
        return self.model.POLICY_TYPE

    @property
    def config(self) -> ChunkedPolicyConfig:
        """The model's config (its ``action_dim`` is the codec's ``model_dim``)."""
        return self.model.config

    @property
    def env_action_dim(self) -> int:
        """Size of the env actions the policy emits."""
        return self.action_codec.env_dim

    def forward(self, obs_history: Tensor) -> tuple[Tensor, Tensor]:
        """``(*B, To, Do)`` -> ``(action_pred (*B, H, A_env), action_chunk (*B, Ta, A_env))``."""
        action_pred, action_chunk = self.model(obs_history)
        return self.action_codec.decode(action_pred), self.action_codec.decode(action_chunk)

    def fit_normalizer(self, observation: Tensor, action: Tensor) -> None:
        """Fit the model's normalizer on ``(N, Do)`` observations and encoded ``(N, A_env)``."""
        self.model.fit_normalizer(observation, self.action_codec.encode(action))

    def set_sampling_seed(self, seed: int | None) -> None:
        """The model's sampling seed."""
        self.model.set_sampling_seed(seed)

    def make_loss(
        self, *, generator: torch.Generator | None, mask_padding: bool
    ) -> EncodedActionLoss:
        """The model's loss on window batches whose ``action`` entry is encoded first."""
        loss = self.model.make_loss(generator=generator, mask_padding=mask_padding)
        return EncodedActionLoss(loss, self.action_codec)

    def optim_groups(self, weight_decay: float) -> list[dict[str, Any]]:
        """The model's AdamW groups."""
        return self.model.optim_groups(weight_decay)

    def sampling_settings(self) -> Mapping[str, Any]:
        """The model's inference settings."""
        return self.model.sampling_settings()

    def with_sampling_overrides(self, **overrides: Any) -> None:
        """Change the model's inference settings (validated by its config)."""
        self.model.with_sampling_overrides(**overrides)


class EncodedActionLoss(LossModule):
    """``loss`` of a batch whose ``action`` entry ``(..., A_env)`` is replaced by its encoding.

    Args:
        loss: The model's loss module.
        codec: The action representation.

    Returns from ``forward``: what ``loss`` returns (its ``loss_*`` entries).
    """

    def __init__(self, loss: nn.Module, codec: ActionCodec) -> None:
        super().__init__()
        self.loss = loss
        self.action_codec = codec

    @property
    def out_keys(self) -> tuple[str, ...]:
        """The wrapped loss's entries."""
        return tuple(getattr(self.loss, "out_keys", ()))

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """The wrapped loss of ``tensordict`` with encoded actions (``tensordict`` is unchanged)."""
        batch = tensordict.copy()  # shallow: only the action entry is replaced
        batch.set(ACTION, self.action_codec.encode(tensordict.get(ACTION)))
        return self.loss(batch)


def with_action_codec(policy: ChunkedPolicy, codec: ActionCodec) -> ChunkedPolicy:
    """``policy`` behind ``codec`` (itself for an identity codec).

    Raises:
        ValueError: ``policy.config.action_dim`` is not the codec's ``model_dim``.
    """
    if not isinstance(codec, IdentityCodec):
        return ActionCodecPolicy(policy, codec)
    if codec.env_dim != policy.config.action_dim:
        raise ValueError(
            f"the policy acts in {policy.config.action_dim}-D actions, the codec in {codec.env_dim}"
        )
    return policy


def split_action_codec(policy: ChunkedPolicy) -> tuple[ChunkedPolicy, ActionCodec]:
    """``(model, codec)`` of ``policy``: ``(policy, identity)`` for a plain policy."""
    if isinstance(policy, ActionCodecPolicy):
        return policy.model, policy.action_codec
    return policy, IdentityCodec(policy.config.action_dim)
