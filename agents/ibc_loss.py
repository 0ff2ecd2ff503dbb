"""IBC's InfoNCE objective with uniform counter-examples (a TorchRL ``LossModule``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from kan_policy.agents.chunk_config import read_window_batch

if TYPE_CHECKING:
    from kan_policy.agents.ibc_policy import IBCPolicy

#: Std of the noise added to the demonstrated chunk (Diffusion Policy's IBC), normalized units.
POSITIVE_NOISE_STD = 1e-4


class IBCInfoNCELoss(LossModule):
    """``-log softmax(logits)[0]`` over the demonstrated chunk and ``train_negatives`` others.

    Per window: the executed chunk ``a[To-1 : To-1+Ta]`` (normalized, plus N(0, 1e-4) noise,
    clipped to the action bounds) is the positive; the counter-examples are drawn uniformly
    within the dataset's normalized action bounds, independently per step and dimension. The
    energy MLP scores all of them given the first To observations. With ``mask_padding``,
    windows whose executed steps include a padded one are left out of the mean.

    Args:
        policy: The :class:`~kan_policy.agents.ibc_policy.IBCPolicy` being trained.
        generator: RNG of the positive noise and the counter-examples.
        mask_padding: Honour the batch's ``is_pad`` entry.

    Returns from ``forward``: ``TensorDict({"loss_infonce": scalar}, batch_size=[])``.
    """

    out_keys = ("loss_infonce",)

    def __init__(
        self, policy: IBCPolicy, *, generator: torch.Generator | None, mask_padding: bool
    ) -> None:
        super().__init__()
        self.policy = policy
        self.generator = generator
        self.mask_padding = bool(mask_padding)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """InfoNCE of one ``[B, H]`` batch with ``observation``, ``action`` (and ``is_pad``)."""
        policy = self.policy
        cfg = policy.config
        action, obs = read_window_batch(tensordict, cfg)
        start = cfg.n_obs_steps - 1
        nobs = policy.normalizer.normalize("observation", obs)
        chunk = policy.normalizer.normalize("action", action[:, start:]).flatten(1)
        low, high = policy.chunk_bounds()
        draw = {"generator": self.generator, "device": chunk.device, "dtype": chunk.dtype}
        noise = POSITIVE_NOISE_STD * torch.randn(chunk.shape, **draw)
        positive = torch.clamp(chunk + noise, low, high)
        uniform = torch.rand((chunk.shape[0], cfg.train_negatives, chunk.shape[1]), **draw)
        candidates = torch.cat([positive[:, None], low + (high - low) * uniform], dim=1)
        logits = policy.energy(nobs.flatten(1), candidates)
        target = torch.zeros(chunk.shape[0], dtype=torch.long, device=chunk.device)
        per_window = F.cross_entropy(logits, target, reduction="none")
        if self.mask_padding:
            valid = (~tensordict.get("is_pad")[:, start:]).all(dim=1).to(per_window.dtype)
            loss = (per_window * valid).sum() / valid.sum().clamp(min=1)
        else:
            loss = per_window.mean()
        return TensorDict({"loss_infonce": loss}, batch_size=[])
