"""Emb-KAN: tokenised KAN stage of KP-C (eqs. (3)-(7) of the KAN Policy paper)."""

import math

import torch
from torch import Tensor, nn

from kan_policy.modules.kan_linear import KANLinear


class OverlapPatchEmbed1d(nn.Module):
    r"""Overlapping patch tokenisation ``LN(Conv1d(x))`` (eqs. (3)-(4)).

    ``Conv1d(C_in, D, kernel_size, stride, padding=kernel_size // 2)`` followed by a LayerNorm
    over channels, returning tokens channels-last. The number of tokens is (eq. (4))
    ``L_patch = floor((L + 2 * (kernel_size // 2) - kernel_size) / stride) + 1``.
    Conv init as the authors': weight ``N(0, sqrt(2 / fan_out))``, bias 0.

    Args:
        in_channels: ``C_in``.
        embed_dim: Token width ``D``.
        kernel_size: Patch size (odd sizes keep the patches centred).
        stride: Patch stride ``s``.
        device: Device of all parameters.
        dtype: Floating dtype of all parameters.

    Shapes:
        ``(B, C_in, L) -> (B, L_patch, D)``.
    """

    def __init__(
        self,
        in_channels: int,
        embed_dim: int,
        kernel_size: int = 3,
        stride: int = 2,
        *,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        for name, value in (
            ("in_channels", in_channels),
            ("embed_dim", embed_dim),
            ("kernel_size", kernel_size),
            ("stride", stride),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        factory = {"device": device, "dtype": dtype}
        self.proj = nn.Conv1d(
            in_channels,
            embed_dim,
            kernel_size,
            stride=stride,
            padding=kernel_size // 2,
            **factory,
        )
        self.norm = nn.LayerNorm(embed_dim, **factory)
        self._init_proj()

    def _init_proj(self) -> None:
        kernel_size, embed_dim = self.proj.kernel_size[0], self.proj.out_channels
        nn.init.normal_(self.proj.weight, 0.0, math.sqrt(2.0 / (kernel_size * embed_dim)))
        nn.init.zeros_(self.proj.bias)

    def reset_parameters(self) -> None:
        """Re-initialise as the constructor does (e.g. after ``to_empty``)."""
        self.proj.reset_parameters()
        self._init_proj()
        self.norm.reset_parameters()

    def num_patches(self, length: int) -> int:
        """``L_patch`` of eq. (4) for an input of ``length`` time steps."""
        k, s = self.proj.kernel_size[0], self.proj.stride[0]
        return (length + 2 * (k // 2) - k) // s + 1

    def forward(self, x: Tensor) -> Tensor:
        """Tokenise.

        Args:
            x: Sequence, shape ``(B, C_in, L)``.

        Returns:
            Tokens, shape ``(B, L_patch, D)``.
        """
        if x.dim() != 3 or x.shape[1] != self.proj.in_channels:
            raise ValueError(
                f"x must have shape (B, {self.proj.in_channels}, L) (in_channels), "
                f"got {tuple(x.shape)}"
            )
        return self.norm(self.proj(x).transpose(1, 2))


class EmbKANBlock(nn.Module):
    r"""Emb-KAN block: ``a * LN(KAN(LN(x))) + b`` with FiLM ``(a, b)`` from the condition.

    Tokens ``x (B, L, D)`` go through LayerNorm, one ``KANLinear(D, D)`` applied per token,
    the SAME LayerNorm again (as in the authors' ``shiftedBlock1d``), then FiLM
    ``a * x + b`` with ``(a, b) = Linear(Mish(cond))`` (eqs. (5)-(7)); no residual. The result
    is returned channels-first ``(B, D, L)`` by a TRANSPOSE: the authors' code uses
    ``x.reshape(B, -1, L)`` on the ``(B, L, D)`` tensor, which scrambles channels and time
    whenever ``L > 1``; this block does not reproduce that defect. The KANLinear has no bias,
    as efficient-kan's; all Linear layers keep PyTorch's default init.

    For channels-first features (e.g. the U-Net decoder's concatenation ``(B, 2D, L)``) pass
    ``x.transpose(1, 2)``.

    Args:
        dim: Token width ``D``.
        cond_dim: Width of the conditioning vector (observation + diffusion-step features).
        grid_size: KANLinear grid intervals ``G``.
        spline_order: KANLinear spline order ``k``.
        base_activation: KANLinear base activation class.
        device: Device of all parameters and buffers.
        dtype: Floating dtype of all parameters and buffers.

    Shapes:
        ``(tokens (B, L, D), cond (B, cond_dim)) -> (B, D, L)``.
    """

    def __init__(
        self,
        dim: int,
        cond_dim: int,
        grid_size: int = 5,
        spline_order: int = 4,
        base_activation: type[nn.Module] = nn.Mish,
        *,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        if isinstance(cond_dim, bool) or not isinstance(cond_dim, int) or cond_dim < 1:
            raise ValueError(f"cond_dim must be an int >= 1, got {cond_dim!r}")
        self.dim = dim
        self.cond_dim = cond_dim
        factory = {"device": device, "dtype": dtype}
        self.kan = KANLinear(
            dim,
            dim,
            bias=False,
            grid_size=grid_size,
            spline_order=spline_order,
            base_activation=base_activation,
            **factory,
        )
        self.norm = nn.LayerNorm(dim, **factory)
        self.cond_encoder = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * dim, **factory))

    def reset_parameters(self) -> None:
        """Re-initialise as the constructor does (e.g. after ``to_empty``)."""
        self.kan.reset_parameters()
        self.norm.reset_parameters()
        self.cond_encoder[1].reset_parameters()

    def forward(self, tokens: Tensor, cond: Tensor) -> Tensor:
        """Apply the block.

        Args:
            tokens: Tokens, shape ``(B, L, D)``.
            cond: Conditioning vectors, shape ``(B, cond_dim)``.

        Returns:
            FiLM-modulated features, channels-first, shape ``(B, D, L)``.
        """
        if tokens.dim() != 3 or tokens.shape[-1] != self.dim:
            raise ValueError(
                f"tokens must have shape (B, L, {self.dim}) (dim), got {tuple(tokens.shape)}"
            )
        if cond.dim() != 2 or cond.shape != (tokens.shape[0], self.cond_dim):
            raise ValueError(
                f"cond must have shape ({tokens.shape[0]}, {self.cond_dim}) (B, cond_dim), "
                f"got {tuple(cond.shape)}"
            )
        x = self.norm(self.kan(self.norm(tokens)))
        scale, shift = self.cond_encoder(cond).unsqueeze(-1).chunk(2, dim=1)
        return scale * x.transpose(1, 2) + shift


class EmbKAN(nn.Module):
    r"""Emb-KAN module: patch embedding followed by an :class:`EmbKANBlock` (eqs. (3)-(7)).

    ``y = EmbKANBlock(OverlapPatchEmbed1d(x), cond)``, with the paper's / authors' defaults
    (kernel 3, stride 2, KANLinear grid 5, order 4, Mish base activation).

    Args:
        in_channels: ``C_in``.
        out_channels: Token width / output channels ``C_out``.
        cond_dim: Width of the conditioning vector.
        kernel_size: Patch size.
        stride: Patch stride.
        grid_size: KANLinear grid intervals.
        spline_order: KANLinear spline order.
        base_activation: KANLinear base activation class.
        device: Device of all parameters and buffers.
        dtype: Floating dtype of all parameters and buffers.

    Shapes:
        ``(x (B, C_in, L), cond (B, cond_dim)) -> (B, C_out, L_patch)``, ``L_patch`` of eq. (4).
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        cond_dim: int,
        kernel_size: int = 3,
        stride: int = 2,
        grid_size: int = 5,
        spline_order: int = 4,
        base_activation: type[nn.Module] = nn.Mish,
        *,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        factory = {"device": device, "dtype": dtype}
        self.patch_embed = OverlapPatchEmbed1d(
            in_channels, out_channels, kernel_size, stride, **factory
        )
        self.block = EmbKANBlock(
            out_channels, cond_dim, grid_size, spline_order, base_activation, **factory
        )

    def reset_parameters(self) -> None:
        """Re-initialise as the constructor does (e.g. after ``to_empty``)."""
        self.patch_embed.reset_parameters()
        self.block.reset_parameters()

    def forward(self, x: Tensor, cond: Tensor) -> Tensor:
        """Apply patch embedding and the Emb-KAN block.

        Args:
            x: Sequence, shape ``(B, C_in, L)``.
            cond: Conditioning vectors, shape ``(B, cond_dim)``.

        Returns:
            Features, shape ``(B, C_out, L_patch)``.
        """
        return self.block(self.patch_embed(x), cond)
