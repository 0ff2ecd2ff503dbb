"""Building blocks of Diffusion Policy's 1-D conditional U-Net (Chi et al., 2023).

Layer for layer these follow Diffusion Policy's ``conv1d_components.py``,
``positional_embedding.py`` and ``conditional_unet1d.py``, so parameter counts match the originals
exactly.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class SinusoidalPosEmb(nn.Module):
    """Sinusoidal embedding of a (diffusion-step) scalar.

    Half the channels are ``sin(t * f_i)``, half ``cos(t * f_i)`` with frequencies
    ``f_i = exp(-i * log(10000) / (half - 1))``, ``i = 0 .. half-1``.

    Args:
        dim: Embedding width, even and at least 4.
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        if dim < 4 or dim % 2:
            raise ValueError(f"dim must be an even integer >= 4, got {dim}")
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        """Embeds steps.

        Args:
            t: Steps, shape (B,), any real dtype.

        Returns:
            Embedding, shape (B, dim), float dtype of ``t`` (float32 for integer ``t``).
        """
        dtype = t.dtype if t.is_floating_point() else torch.float32
        half = self.dim // 2
        scale = math.log(10000) / (half - 1)
        freqs = torch.exp(torch.arange(half, device=t.device, dtype=dtype) * -scale)
        args = t.to(dtype)[:, None] * freqs[None, :]
        return torch.cat((args.sin(), args.cos()), dim=-1)


class DiffusionStepEncoder(nn.Sequential):
    """Diffusion-step encoder: ``SinusoidalPosEmb(d) -> Linear(d, 4d) -> Mish -> Linear(4d, d)``.

    Maps steps (B,) to features (B, d).

    Args:
        dim: Embedding width d (Diffusion Policy uses 256).
    """

    def __init__(self, dim: int) -> None:
        super().__init__(
            SinusoidalPosEmb(dim), nn.Linear(dim, dim * 4), nn.Mish(), nn.Linear(dim * 4, dim)
        )


class Conv1dBlock(nn.Sequential):
    """``Conv1d(k, padding=k//2) -> GroupNorm -> Mish``; (B, C_in, L) -> (B, C_out, L) for odd k.

    Args:
        in_channels: C_in.
        out_channels: C_out, divisible by ``n_groups``.
        kernel_size: Odd convolution width k.
        n_groups: GroupNorm groups.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, n_groups: int = 8):
        if kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be odd to keep the length, got {kernel_size}")
        if out_channels % n_groups:
            raise ValueError(
                f"out_channels ({out_channels}) must be divisible by n_groups ({n_groups})"
            )
        super().__init__(
            nn.Conv1d(in_channels, out_channels, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, out_channels),
            nn.Mish(),
        )


class Downsample1d(nn.Conv1d):
    """Strided convolution ``Conv1d(C, C, 3, stride=2, padding=1)``: (B, C, L) -> (B, C, ceil(L/2)).

    Args:
        dim: Channels C.
    """

    def __init__(self, dim: int) -> None:
        super().__init__(dim, dim, 3, stride=2, padding=1)


class Upsample1d(nn.ConvTranspose1d):
    """``ConvTranspose1d(C, C, 4, stride=2, padding=1)``: (B, C, L) -> (B, C, 2L).

    Args:
        dim: Channels C.
    """

    def __init__(self, dim: int) -> None:
        super().__init__(dim, dim, 4, stride=2, padding=1)


class ConditionalResidualBlock1D(nn.Module):
    """Residual block with FiLM conditioning (Diffusion Policy's ``ConditionalResidualBlock1D``).

    ``h = Conv1dBlock(x)``; ``(a, b) = Linear(Mish(cond))``; ``h = a * h + b`` (FiLM) or ``h + b``;
    ``out = Conv1dBlock(h) + residual(x)`` with a 1x1 convolution as residual when C_in != C_out.

    Args:
        in_channels: C_in.
        out_channels: C_out, divisible by ``n_groups``.
        cond_dim: Width of the conditioning vector.
        kernel_size: Odd convolution width.
        n_groups: GroupNorm groups.
        cond_predict_scale: If True, FiLM scale and bias; else bias only.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        cond_dim: int,
        kernel_size: int = 3,
        n_groups: int = 8,
        cond_predict_scale: bool = False,
    ) -> None:
        super().__init__()
        self.blocks = nn.ModuleList(
            [
                Conv1dBlock(in_channels, out_channels, kernel_size, n_groups),
                Conv1dBlock(out_channels, out_channels, kernel_size, n_groups),
            ]
        )
        self.out_channels = out_channels
        self.cond_predict_scale = cond_predict_scale
        cond_channels = 2 * out_channels if cond_predict_scale else out_channels
        self.cond_encoder = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, cond_channels))
        self.residual_conv = (
            nn.Conv1d(in_channels, out_channels, 1)
            if in_channels != out_channels
            else nn.Identity()
        )

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Applies the block.

        Args:
            x: Features, shape (B, C_in, L).
            cond: Conditioning vector, shape (B, cond_dim).

        Returns:
            Features, shape (B, C_out, L).
        """
        out = self.blocks[0](x)
        embed = self.cond_encoder(cond).unsqueeze(-1)
        if self.cond_predict_scale:
            scale, bias = embed.split(self.out_channels, dim=1)
            out = scale * out + bias
        else:
            out = out + embed
        return self.blocks[1](out) + self.residual_conv(x)
