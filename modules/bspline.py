"""B-spline maths for uniform knot vectors (the grids of eq. (6) of the KAN Policy paper).

A KAN grid has ``G`` equal intervals on ``[lo, hi]`` and is extended by ``k`` knots on each side,
so it holds ``G + 2k + 1`` knots ``g_m = lo + (m - k) h`` with ``h = (hi - lo) / G`` and supports
``G + k`` B-spline bases of order ``k``. Basis ``j`` is non-zero on ``[g_j, g_{j+k+1})`` only.
"""

import torch
from torch import Tensor


def uniform_knots(
    grid_size: int,
    spline_order: int,
    grid_range: tuple[float, float],
    *,
    device: torch.device | str | None = None,
    dtype: torch.dtype | None = None,
) -> Tensor:
    """Extended uniform knot vector ``g_m = lo + (m - k) h`` for ``m = 0 .. G + 2k``.

    Args:
        grid_size: Number of intervals ``G`` on ``grid_range``.
        spline_order: Spline order (polynomial degree) ``k``.
        grid_range: ``(lo, hi)`` of the inner grid, ``lo < hi``, both finite.
        device: Device of the result.
        dtype: Floating dtype of the result.

    Returns:
        Knots, shape ``(G + 2k + 1,)``.
    """
    lo, hi = grid_range
    step = (hi - lo) / grid_size
    steps = torch.arange(-spline_order, grid_size + spline_order + 1, device=device, dtype=dtype)
    return steps * step + lo


def uniform_bspline_basis(x: Tensor, grid: Tensor, spline_order: int) -> Tensor:
    """All ``G + k`` B-spline bases of a uniform extended grid, evaluated in closed form.

    Equals the Cox-de Boor recursion with half-open order-0 intervals ``[g_m, g_{m+1})``
    (so every basis is 0 outside ``[g_0, g_{G+2k})``). Instead of recursing over the whole grid,
    each ``x`` is located in its knot interval ``i`` and the ``k + 1`` non-zero bases there are
    evaluated from the local coordinate ``u in [0, 1)`` with the uniform recursion
    ``b_d[r] = ((u + d - r) b_{d-1}[r-1] + (r + 1 - u) b_{d-1}[r]) / d``, where ``b_d[r]`` is
    basis ``i - d + r``. All its weights are non-negative, so unlike the truncated-power formula it
    has no cancellation. The position is measured from the middle knot to halve the rounding of
    ``(x - g) / h`` in low precision. Differentiable in ``x``; only uniform grids are supported.

    Args:
        x: Inputs, shape ``(..., in)``.
        grid: Uniform extended knots per input feature, shape ``(in, G + 2k + 1)``.
        spline_order: Spline order ``k >= 1``.

    Returns:
        Basis values, shape ``(..., in, G + k)``.
    """
    k = spline_order
    num_intervals = grid.shape[-1] - 1
    middle = num_intervals // 2
    inv_step = num_intervals / (grid[:, -1] - grid[:, 0])
    s = (x - grid[:, middle]) * inv_step
    floor_s = torch.floor(s)
    u = s - floor_s
    interval = floor_s + middle
    local = [torch.ones_like(u)]
    for d in range(1, k + 1):
        inv_d = 1.0 / d
        nxt = []
        for r in range(d + 1):
            term = None
            if r >= 1:
                term = (u + (d - r)) * local[r - 1]
            if r < d:
                right = ((r + 1) - u) * local[r]
                term = right if term is None else term + right
            nxt.append(term * inv_d)
        local = nxt
    # local[r] is basis j = i - k + r; an interval outside [0, G + 2k) matches no slot -> all 0.
    slots = torch.arange(num_intervals, device=x.device, dtype=x.dtype)
    one_hot = (interval.unsqueeze(-1) == slots).to(x.dtype)
    num_bases = num_intervals - k
    basis = one_hot[..., k : k + num_bases] * local[0].unsqueeze(-1)
    for r in range(1, k + 1):
        basis = basis + one_hot[..., k - r : k - r + num_bases] * local[r].unsqueeze(-1)
    return basis
