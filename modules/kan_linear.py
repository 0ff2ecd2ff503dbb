"""KANLinear: a Kolmogorov-Arnold layer with B-spline edge functions (efficient-kan layout)."""

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from kan_policy.modules.bspline import uniform_bspline_basis, uniform_knots
from kan_policy.modules.lazy_compile import LazyCompiled


def _kan_linear_forward(
    x: Tensor,
    grid: Tensor,
    base_weight: Tensor,
    spline_weight: Tensor,
    spline_scaler: Tensor,
    bias: Tensor | None,
    activation: Callable[[Tensor], Tensor],
    spline_order: int,
) -> Tensor:
    """``[act(x) | B(x)] @ [W_base | W_spline * scaler]^T + bias`` as one GEMM; x is (N, in)."""
    basis = uniform_bspline_basis(x, grid, spline_order)
    features = torch.cat([activation(x), basis.flatten(-2)], dim=-1)
    scaled_spline = spline_weight * spline_scaler.unsqueeze(-1)
    weight = torch.cat([base_weight, scaled_spline.flatten(1)], dim=1)
    return F.linear(features, weight, bias)


_KAN_LINEAR_FORWARD = LazyCompiled(_kan_linear_forward)


def _check_positive_int(name: str, value: object, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return value


def _check_grid_range(grid_range: object) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in grid_range)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ValueError(
            f"grid_range must be a pair (lo, hi) of floats, got {grid_range!r}"
        ) from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"grid_range must be finite with lo < hi, got {grid_range!r}")
    return lo, hi


class KANLinear(nn.Module):
    r"""Kolmogorov-Arnold layer: a learnable B-spline function on every input-output edge.

    Implements, for ``x`` of shape ``(..., in)``,

    .. math::
        y_o = \sum_i w^b_{oi}\,\mathrm{act}(x_i)
              + \sum_i \sum_{c} (w^s_{oic}\, s_{oi})\, B_c(x_i) + b_o,

    where ``B_c`` are the ``G + k`` B-splines of order ``k`` on the uniform grid of eq. (6) of the
    KAN Policy paper (``G`` intervals on ``grid_range``, extended by ``k`` knots on each side).
    Parameter names, shapes and initialisation follow efficient-kan, so its state dicts load
    (with ``bias=False`` strictly; efficient-kan has no bias). The basis is evaluated in closed
    form (exact w.r.t. Cox-de Boor, see :func:`~kan_policy.modules.bspline.uniform_bspline_basis`)
    and both branches run as ONE matmul ``[act(x) | B(x)] @ [W_base | W_spline * scaler]^T``;
    in float32 that kernel is ``torch.compile``-d on first use (see
    :mod:`kan_policy.modules.lazy_compile`). Grids must stay uniform, so there is no
    ``update_grid``. Signature-compatible with ``nn.Linear`` (``torchrl.modules.MLP(layer_class=
    KANLinear)`` works).

    Args:
        in_features: Input width ``in``.
        out_features: Output width ``out``.
        bias: Add a learnable bias ``(out,)`` (initialised like ``nn.Linear``'s).
        grid_size: Number of grid intervals ``G``.
        spline_order: Spline order (degree) ``k >= 1``.
        grid_range: ``(lo, hi)`` of the inner grid, in units of ``x``.
        base_activation: Class (or module instance) of the base branch activation.
        scale_noise: Amplitude of the random spline curves fitted at init.
        scale_base: Gain factor of the kaiming-uniform init of ``base_weight``.
        scale_spline: Gain factor of the kaiming-uniform init of ``spline_scaler``.
        device: Device of parameters and buffers.
        dtype: Floating dtype of parameters and buffers.

    Attributes:
        base_weight: ``(out, in)``.
        spline_weight: ``(out, in, G + k)``.
        spline_scaler: ``(out, in)``.
        bias: ``(out,)`` or ``None``.
        grid: Buffer ``(in, G + 2k + 1)``, the knots of every input feature.
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        bias: bool = True,
        *,
        grid_size: int = 5,
        spline_order: int = 3,
        grid_range: tuple[float, float] = (-1.0, 1.0),
        base_activation: type[nn.Module] | nn.Module = nn.SiLU,
        scale_noise: float = 0.1,
        scale_base: float = 1.0,
        scale_spline: float = 1.0,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        self.in_features = _check_positive_int("in_features", in_features)
        self.out_features = _check_positive_int("out_features", out_features)
        self.grid_size = _check_positive_int("grid_size", grid_size)
        self.spline_order = _check_positive_int("spline_order", spline_order)
        self.grid_range = _check_grid_range(grid_range)
        self.scale_noise = float(scale_noise)
        self.scale_base = float(scale_base)
        self.scale_spline = float(scale_spline)
        if isinstance(base_activation, nn.Module):
            self.base_activation = base_activation
        elif isinstance(base_activation, type) and issubclass(base_activation, nn.Module):
            self.base_activation = base_activation()
        else:
            raise TypeError(
                "base_activation must be an nn.Module subclass or instance, "
                f"got {base_activation!r}"
            )
        factory = {"device": device, "dtype": dtype}
        num_knots = grid_size + 2 * spline_order + 1
        self.register_buffer("grid", torch.empty(in_features, num_knots, **factory))
        num_bases = grid_size + spline_order
        self.base_weight = nn.Parameter(torch.empty(out_features, in_features, **factory))
        self.spline_weight = nn.Parameter(
            torch.empty(out_features, in_features, num_bases, **factory)
        )
        self.spline_scaler = nn.Parameter(torch.empty(out_features, in_features, **factory))
        if bias:
            self.bias = nn.Parameter(torch.empty(out_features, **factory))
        else:
            self.register_parameter("bias", None)
        self.register_load_state_dict_post_hook(_check_loaded_grid)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Efficient-kan's init: kaiming-uniform base and scaler, splines fitted to small noise.

        The spline coefficients are the least-squares (minimum-norm) fit of random curves of
        amplitude ``scale_noise / G`` sampled at the ``G + 1`` inner knots. The grid buffer is
        rewritten to the constructor's uniform knots, so ``module.to_empty(device=...)`` followed
        by ``reset_parameters()`` gives a valid layer; on the meta device nothing is computed.
        """
        k = self.spline_order
        knots = uniform_knots(self.grid_size, k, self.grid_range, dtype=self.grid.dtype)
        grid = knots.expand(self.in_features, -1)
        nn.init.kaiming_uniform_(self.base_weight, a=math.sqrt(5) * self.scale_base)
        with torch.no_grad():
            self.grid.copy_(grid)
            if not self.spline_weight.is_meta:
                grid = grid.double()
                points = grid[:, k:-k].T  # (G + 1, in)
                noise = torch.rand(points.shape[0], self.in_features, self.out_features) - 0.5
                noise = noise * (self.scale_noise / self.grid_size)
                design = uniform_bspline_basis(points, grid, k).transpose(0, 1)  # (in, G+1, G+k)
                coeff = torch.linalg.lstsq(design, noise.double().transpose(0, 1)).solution
                self.spline_weight.copy_(coeff.permute(2, 0, 1))
        nn.init.kaiming_uniform_(self.spline_scaler, a=math.sqrt(5) * self.scale_spline)
        if self.bias is not None:
            bound = 1.0 / math.sqrt(self.in_features)
            nn.init.uniform_(self.bias, -bound, bound)

    def _check_input(self, x: Tensor) -> None:
        if not isinstance(x, Tensor):
            raise TypeError(f"x must be a torch.Tensor, got {type(x).__name__}")
        if x.dim() < 1 or x.shape[-1] != self.in_features:
            raise ValueError(
                f"x must have shape (..., {self.in_features}) (in_features), got {tuple(x.shape)}"
            )

    def b_splines(self, x: Tensor) -> Tensor:
        """B-spline basis values of every input feature.

        Args:
            x: Inputs, shape ``(..., in)``.

        Returns:
            Basis values, shape ``(..., in, G + k)``; all 0 outside the extended grid.
        """
        self._check_input(x)
        return uniform_bspline_basis(x, self.grid, self.spline_order)

    @property
    def scaled_spline_weight(self) -> Tensor:
        """``spline_weight * spline_scaler[..., None]``, shape ``(out, in, G + k)``."""
        return self.spline_weight * self.spline_scaler.unsqueeze(-1)

    def forward(self, x: Tensor) -> Tensor:
        """Apply the layer.

        Args:
            x: Inputs, shape ``(..., in)``.

        Returns:
            Outputs, shape ``(..., out)``.
        """
        self._check_input(x)
        leading = x.shape[:-1]
        out = _KAN_LINEAR_FORWARD(
            x.reshape(-1, self.in_features),
            self.grid,
            self.base_weight,
            self.spline_weight,
            self.spline_scaler,
            self.bias,
            self.base_activation,
            self.spline_order,
        )
        return out.reshape(*leading, self.out_features)

    def regularization_loss(
        self, regularize_activation: float = 1.0, regularize_entropy: float = 1.0
    ) -> Tensor:
        """Efficient-kan's weight-based stand-in for pykan's L1 + entropy regulariser.

        Args:
            regularize_activation: Weight of the L1 term ``sum_{o,i} mean_c |w^s_{oic}|``.
            regularize_entropy: Weight of the entropy of those per-edge L1 values.

        Returns:
            Scalar loss.
        """
        l1_fake = self.spline_weight.abs().mean(-1)
        activation_loss = l1_fake.sum()
        p = l1_fake / activation_loss
        entropy_loss = -torch.sum(p * p.log())
        return regularize_activation * activation_loss + regularize_entropy * entropy_loss

    def extra_repr(self) -> str:
        """Constructor settings shown by ``print(module)``."""
        return (
            f"in_features={self.in_features}, out_features={self.out_features}, "
            f"bias={self.bias is not None}, grid_size={self.grid_size}, "
            f"spline_order={self.spline_order}, grid_range={self.grid_range}"
        )


def _check_loaded_grid(module: KANLinear, incompatible_keys: object) -> None:
    """Reject loaded grids that the closed-form basis cannot represent (non-uniform or NaN)."""
    grid = module.grid.detach().double()
    steps = grid.diff(dim=-1)
    mean_step = steps.mean(dim=-1, keepdim=True)
    uniform = torch.isfinite(grid).all() and bool((mean_step > 0).all())
    if uniform:
        uniform = bool(torch.allclose(steps, mean_step.expand_as(steps), rtol=1e-4, atol=0.0))
    if not uniform:
        raise ValueError(
            "grid must hold finite, increasing, uniformly spaced knots per input feature "
            "(KANLinear supports uniform grids only; a grid from efficient-kan's update_grid "
            "is not uniform)"
        )
