"""BET's training objective over window batches (a TorchRL ``LossModule``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.objectives import LossModule

from kan_policy.agents.chunk_config import read_window_batch

if TYPE_CHECKING:
    from kan_policy.agents.bet_policy import BETPolicy


def focal_loss(logits: Tensor, target: Tensor, gamma: float) -> Tensor:
    """``-(1 - p_t) ** gamma * log p_t`` per sample (Lin et al. 2017; gamma 0: cross-entropy).

    Args:
        logits: ``(N, K)`` class logits.
        target: ``(N,)`` int64 classes.
        gamma: Focusing exponent >= 0.

    Returns:
        ``(N,)`` losses.
    """
    log_pt = F.log_softmax(logits, dim=-1).gather(-1, target[:, None])[:, 0]
    return -((1 - log_pt.exp()) ** gamma) * log_pt


def masked_mean(values: Tensor, valid: Tensor | None) -> Tensor:
    """Mean of ``values (B, H, ...)`` over the steps where ``valid (B, H)`` (all if ``None``).

    An all-padded batch gives 0, not NaN.
    """
    if valid is None:
        return values.mean()
    weights = valid.reshape(*valid.shape, *([1] * (values.ndim - 2))).to(values.dtype)
    per_step = values[0, 0].numel()
    return (values * weights).sum() / (weights.sum() * per_step).clamp(min=1)


class BETLoss(LossModule):
    """Focal loss on the k-means bin of every window action plus the scaled MSE of its offset.

    Per step ``t`` of a ``[B, H]`` window: the target bin is the nearest centre to the
    normalized action, the target offset its residual; ``loss_bins`` is the focal loss of the
    predicted bin logits and ``loss_offsets`` is ``offset_loss_scale`` times the MSE of the
    predicted offset *of the target bin* (BET's losses; the Trainer minimises their sum).
    Observations after the first To are masked as at inference. With ``mask_padding``, steps
    flagged in ``is_pad`` are left out of both means.

    Args:
        policy: The :class:`~kan_policy.agents.bet_policy.BETPolicy` being trained (its bins
            must be fitted).
        mask_padding: Honour the batch's ``is_pad`` entry.

    Returns from ``forward``: ``TensorDict({"loss_bins", "loss_offsets"}, batch_size=[])``.
    """

    out_keys = ("loss_bins", "loss_offsets")

    def __init__(self, policy: BETPolicy, *, mask_padding: bool) -> None:
        super().__init__()
        self.policy = policy
        self.mask_padding = bool(mask_padding)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Losses of one ``[B, H]`` batch with ``observation``, ``action`` (and ``is_pad``)."""
        policy = self.policy
        cfg = policy.config
        action, obs = read_window_batch(tensordict, cfg)
        if not bool(policy.bins.fitted):
            raise RuntimeError("the action bins are not fitted: call fit_normalizer first")
        valid = ~tensordict.get("is_pad") if self.mask_padding else None
        nobs = policy.normalizer.normalize("observation", obs)
        naction = policy.normalizer.normalize("action", action)
        target_bins, target_offsets = policy.bins.encode(naction)
        logits, offsets = policy.predict_bins(nobs)
        per_step = focal_loss(
            logits.reshape(-1, cfg.num_bins), target_bins.reshape(-1), cfg.focal_loss_gamma
        ).reshape(target_bins.shape)
        index = target_bins[..., None, None].expand(*target_bins.shape, 1, cfg.action_dim)
        chosen = offsets.gather(2, index)[:, :, 0]  # (B, H, A): the target bin's offset
        error = (chosen - target_offsets).square()
        return TensorDict(
            {
                "loss_bins": masked_mean(per_step, valid),
                "loss_offsets": cfg.offset_loss_scale * masked_mean(error, valid),
            },
            batch_size=[],
        )
