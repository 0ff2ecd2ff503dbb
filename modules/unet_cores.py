"""Cores (bottlenecks) of the conditional U-Net: DP-C's residual mid blocks, KP-C's Emb-KAN stages.

A core maps the deepest U-Net features ``(B, C, L)`` and the conditioning vector ``(B, cond_dim)``
to features of the same shape ``(B, C, L)``; ``ConditionalUnet1D`` builds one through a
``core_builder(dim, cond_dim)`` callable.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from kan_policy.modules.emb_kan import EmbKAN, EmbKANBlock
from kan_policy.modules.unet_blocks import ConditionalResidualBlock1D, Upsample1d


class ResidualMidCore(nn.Module):
    """DP-C's mid modules: ``n_blocks`` conditional residual blocks at the deepest width.

    Args:
        dim: Channels C of the deepest U-Net level.
        cond_dim: Width of the conditioning vector.
        kernel_size: Odd convolution width.
        n_groups: GroupNorm groups.
        cond_predict_scale: FiLM scale and bias (True) or bias only.
        n_blocks: Number of residual blocks (Diffusion Policy: 2).
    """

    def __init__(
        self,
        dim: int,
        cond_dim: int,
        kernel_size: int = 5,
        n_groups: int = 8,
        cond_predict_scale: bool = True,
        n_blocks: int = 2,
    ) -> None:
        super().__init__()
        self.blocks = nn.ModuleList(
            ConditionalResidualBlock1D(
                dim, dim, cond_dim, kernel_size, n_groups, cond_predict_scale
            )
            for _ in range(n_blocks)
        )

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Applies the blocks.

        Args:
            x: Features, shape (B, C, L).
            cond: Conditioning vector, shape (B, cond_dim).

        Returns:
            Features, shape (B, C, L).
        """
        for block in self.blocks:
            x = block(x, cond)
        return x


def _crop_to_length(x: torch.Tensor, length: int) -> torch.Tensor:
    """Crops an upsampled (B, C, 2*ceil(length/2)) tensor back to (B, C, length).

    A stride-2 patch embedding of an odd length L gives ceil(L/2) tokens, whose 2x upsampling is
    one position longer than the skip it must be concatenated with; the surplus last position is
    dropped.
    """
    surplus = x.shape[-1] - length
    if surplus not in (0, 1):
        raise ValueError(f"upsampled length {x.shape[-1]} cannot be cropped to {length}")
    return x[..., :length]


class EmbKANCore(nn.Module):
    """KP-C's Emb-KAN core (KAN Policy, Fig. 2), in place of DP-C's mid blocks.

    With C = ``dim`` = ``embed_dims[0]``, E1 = ``embed_dims[1]``, E2 = ``embed_dims[2]``, L the
    input length, L1 = ceil(L/2), L2 = ceil(L1/2)::

        t_skip = EmbKAN(C -> E1)(x)                      # patch embed k3 s2 + block: (B, E1, L1)
        h = EmbKAN(E1 -> E2)(t_skip)                     # (B, E2, L2)
        h = mish(up(ResBlock(E2 -> E1)(h)))[..., :L1]    # (B, E1, L1)
        h = EmbKANBlock(2 E1)(cat(h, t_skip))            # (B, 2 E1, L1)
        out = mish(up(ResBlock(2 E1 -> C)(h)))[..., :L]  # (B, C, L)

    Differences from the authors' ``conditional_unet1d.py`` (Zack-C-bot/kan-policy): the Emb-KAN
    blocks turn tokens back into channels-first features with a transpose (the authors reshape a
    (B, L, C) tensor to (B, C, L), which scrambles channels and time whenever L > 1; the paper's
    ``a * LN(x) + b`` needs the transpose), and odd token lengths are supported by cropping each
    upsampled map to its skip's length (the authors' code only runs where every length is even or
    1). The authors' unused ``norm3``, ``norm4`` and ``dnorm3`` LayerNorms are not built.

    Args:
        dim: Channels C of the deepest U-Net level (the authors' ``embed_dims[0]``).
        cond_dim: Width of the conditioning vector.
        embed_dims: (C, E1, E2); ``embed_dims[0]`` must equal ``dim``.
        kernel_size: Odd convolution width of the two decoder residual blocks.
        n_groups: GroupNorm groups of the decoder residual blocks (divides E1 and C).
        cond_predict_scale: FiLM scale and bias in the decoder residual blocks.
        grid_size: KANLinear grid intervals G.
        spline_order: KANLinear spline order k.
    """

    def __init__(
        self,
        dim: int,
        cond_dim: int,
        embed_dims: tuple[int, int, int],
        kernel_size: int = 5,
        n_groups: int = 8,
        cond_predict_scale: bool = True,
        grid_size: int = 5,
        spline_order: int = 4,
    ) -> None:
        super().__init__()
        if len(embed_dims) != 3 or embed_dims[0] != dim:
            raise ValueError(
                f"embed_dims must be (dim={dim}, E1, E2) with embed_dims[0] == dim, "
                f"got {embed_dims}"
            )
        _, e1, e2 = embed_dims
        kan = {"grid_size": grid_size, "spline_order": spline_order, "base_activation": nn.Mish}
        self.encoder1 = EmbKAN(dim, e1, cond_dim, kernel_size=3, stride=2, **kan)
        self.encoder2 = EmbKAN(e1, e2, cond_dim, kernel_size=3, stride=2, **kan)
        res = {"kernel_size": kernel_size, "n_groups": n_groups}
        self.decoder1 = ConditionalResidualBlock1D(
            e2, e1, cond_dim, cond_predict_scale=cond_predict_scale, **res
        )
        self.up1 = Upsample1d(e1)
        self.fusion = EmbKANBlock(2 * e1, cond_dim, **kan)
        self.decoder2 = ConditionalResidualBlock1D(
            2 * e1, dim, cond_dim, cond_predict_scale=cond_predict_scale, **res
        )
        self.up2 = Upsample1d(dim)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Applies the Emb-KAN core.

        Args:
            x: Features, shape (B, C, L).
            cond: Conditioning vector, shape (B, cond_dim).

        Returns:
            Features, shape (B, C, L).
        """
        t_skip = self.encoder1(x, cond)
        h = self.encoder2(t_skip, cond)
        h = _crop_to_length(F.mish(self.up1(self.decoder1(h, cond))), t_skip.shape[-1])
        h = self.fusion(torch.cat((h, t_skip), dim=1).transpose(1, 2), cond)
        return _crop_to_length(F.mish(self.up2(self.decoder2(h, cond))), x.shape[-1])
