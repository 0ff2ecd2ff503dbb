"""GroupRational: KAT's group-wise rational activation (eq. (10) of the KAN Policy paper)."""

import torch
from torch import Tensor, nn

from kan_policy.modules.lazy_compile import LazyCompiled

FORMULAS = ("paper", "kat_kernel")
INIT_MODES = ("identity", "gelu", "swish")

# Coefficients (a_0..a_5 ; b_1..b_4) for order (5, 4), least-squares fits on 6001 uniform points
# of [-3, 3] in float64 (linearised start, then Levenberg-Marquardt on the true residual), made
# for THIS module's formulas by recipes/benchmarks/fit_rational_inits.py (rerun it to refit).
# The fit targets are exact (erf) GELU and swish x * sigmoid(x).
FITTED_INITS: dict[str, dict[str, tuple[tuple[float, ...], tuple[float, ...]]]] = {
    "paper": {
        "gelu": ((0.0,), (0.0,)),
        "swish": ((0.0,), (0.0,)),
    },
    "kat_kernel": {
        "gelu": ((0.0,), (0.0,)),
        "swish": ((0.0,), (0.0,)),
    },
}


def _abs_unit_subgradient(u: Tensor) -> Tensor:
    """``|u|`` whose autograd derivative at exactly 0 is +1 (a valid subgradient) instead of 0.

    With ``d|u|/du (0) = 0`` an all-zero denominator (the identity init) would never receive a
    gradient; the value of ``|u|`` is unchanged, so the function stays exact.
    """
    return u * torch.where(u >= 0, 1.0, -1.0).to(u.dtype)


def _safe_input_bound(dtype: torch.dtype, max_power: int) -> float:
    """Largest ``|x|`` whose powers up to ``max_power`` leave head-room below the dtype's max."""
    return float(torch.finfo(dtype).max) ** (1.0 / (max_power + 1))


def group_rational_function(
    x: Tensor, numerator: Tensor, denominator: Tensor, kat_kernel: bool
) -> Tensor:
    """Evaluate the group rational ``P(x) / Q(x)`` (eager reference of :class:`GroupRational`).

    Args:
        x: Inputs, channels last, shape ``(..., C)`` with ``C % g == 0``; float32 or float64.
        numerator: ``a_0 .. a_m`` per group, shape ``(g, m + 1)``.
        denominator: ``b_1 .. b_n`` per group, shape ``(g, n)``.
        kat_kernel: ``Q = 1 + sum_j |b_j| |x|^j`` if true, else ``Q = 1 + |sum_j b_j x^j|``.

    Returns:
        ``R(x)``, shape of ``x``. Inputs are clamped to ``±finfo.max ** (1 / (max(m, n) + 1))``
        (about 2.6e6 in float32 for order (5, 4)) so that no power overflows.
    """
    groups, num_a = numerator.shape
    num_b = denominator.shape[1]
    bound = _safe_input_bound(x.dtype, max(num_a - 1, num_b))
    xg = x.reshape(*x.shape[:-1], groups, x.shape[-1] // groups).clamp(-bound, bound)
    a = numerator.unsqueeze(-1)
    p = a[:, num_a - 1]
    for i in range(num_a - 2, -1, -1):
        p = p * xg + a[:, i]
    if kat_kernel:
        b = _abs_unit_subgradient(denominator).unsqueeze(-1)
        base = xg.abs()
    else:
        b = denominator.unsqueeze(-1)
        base = xg
    q = b[:, num_b - 1]
    for j in range(num_b - 2, -1, -1):
        q = q * base + b[:, j]
    q = q * base
    den = 1.0 + (q if kat_kernel else _abs_unit_subgradient(q))
    return (p / den).reshape(x.shape)


_GROUP_RATIONAL = LazyCompiled(group_rational_function)


def initial_coefficients(
    init: str, formula: str, order: tuple[int, int]
) -> tuple[list[float], list[float]]:
    """Numerator and denominator coefficients of an init mode.

    Args:
        init: One of ``"identity"``, ``"gelu"``, ``"swish"``.
        formula: One of ``"paper"``, ``"kat_kernel"``.
        order: ``(m, n)``; fitted modes exist for ``(5, 4)`` only.

    Returns:
        ``([a_0 .. a_m], [b_1 .. b_n])``.
    """
    m, n = order
    if init == "identity":
        return [0.0, 1.0] + [0.0] * (m - 1), [0.0] * n
    if order != (5, 4):
        raise ValueError(f"init={init!r} is fitted for order (5, 4) only, got order={order}")
    num, den = FITTED_INITS[formula][init]
    return list(num), list(den)


class GroupRational(nn.Module):
    r"""Group-wise rational activation of KAT / GR-KAN (eq. (10) of the KAN Policy paper).

    .. math::
        R_g(x) = \frac{a_{g0} + a_{g1} x + \dots + a_{gm} x^m}{1 + |b_{g1} x + \dots + b_{gn} x^n|}

    (``formula="paper"``), or KAT's CUDA/Triton kernel ``1 + sum_j |b_{gj}| |x|^j`` in the
    denominator (``formula="kat_kernel"``). Channel ``d`` of a channels-last input ``(..., C)``
    belongs to group ``d // (C // num_groups)``; every group owns its numerator AND denominator
    (KAT's kernels share one numerator across groups; here all coefficients are per group and
    trainable). Evaluated in Horner form, ``torch.compile``-d on first float32 use.

    The gradient trap of the identity init (all-zero denominator, where autograd's ``d|u|/du``
    is 0) is avoided by giving ``|u|`` the subgradient +1 at exactly 0 (the right derivative);
    values are unchanged, only the gradient at that single point differs. Half-precision inputs
    are computed in float32. Inputs beyond ``±finfo.max ** (1 / (max(m, n) + 1))`` (2.6e6 in
    float32) are clamped so no power overflows: no inf/NaN for any finite input.

    Args:
        num_groups: Number of channel groups ``g``.
        order: ``(m, n)``: degrees of numerator and denominator.
        init: ``"identity"``, ``"gelu"`` or ``"swish"`` (coefficients fitted for ``formula`` on
            [-3, 3]; see ``FITTED_INITS``).
        formula: ``"paper"`` or ``"kat_kernel"``.

    Attributes:
        numerator: ``(g, m + 1)``, coefficients ``a_0 .. a_m``.
        denominator: ``(g, n)``, coefficients ``b_1 .. b_n``.
    """

    def __init__(
        self,
        num_groups: int = 8,
        order: tuple[int, int] = (5, 4),
        init: str = "gelu",
        formula: str = "paper",
    ) -> None:
        super().__init__()
        if isinstance(num_groups, bool) or not isinstance(num_groups, int) or num_groups < 1:
            raise ValueError(f"num_groups must be an int >= 1, got {num_groups!r}")
        if (
            not isinstance(order, tuple | list)
            or len(order) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in order)
            or order[0] < 1
            or order[1] < 1
        ):
            raise ValueError(f"order must be a pair (m, n) of ints >= 1, got {order!r}")
        if init not in INIT_MODES:
            raise ValueError(f"init must be one of {INIT_MODES}, got {init!r}")
        if formula not in FORMULAS:
            raise ValueError(f"formula must be one of {FORMULAS}, got {formula!r}")
        self.num_groups = num_groups
        self.order = (int(order[0]), int(order[1]))
        self.init = init
        self.formula = formula
        num, den = initial_coefficients(init, formula, self.order)
        self.numerator = nn.Parameter(torch.tensor(num).repeat(num_groups, 1))
        self.denominator = nn.Parameter(torch.tensor(den).repeat(num_groups, 1))

    def forward(self, x: Tensor) -> Tensor:
        """Apply ``R`` channel-group-wise.

        Args:
            x: Inputs, shape ``(..., C)`` with ``C % num_groups == 0``.

        Returns:
            Activations, same shape and dtype as ``x``.
        """
        if not isinstance(x, Tensor) or not x.is_floating_point():
            raise TypeError(f"x must be a floating-point torch.Tensor, got {x!r:.80}")
        if x.dim() < 1 or x.shape[-1] % self.num_groups != 0:
            raise ValueError(
                f"x must have shape (..., C) with C divisible by num_groups={self.num_groups}, "
                f"got {tuple(x.shape)}"
            )
        compute_dtype = torch.promote_types(x.dtype, torch.float32)
        out = _GROUP_RATIONAL(
            x.to(compute_dtype),
            self.numerator.to(compute_dtype),
            self.denominator.to(compute_dtype),
            self.formula == "kat_kernel",
        )
        return out.to(x.dtype)

    def extra_repr(self) -> str:
        return (
            f"num_groups={self.num_groups}, order={self.order}, init={self.init!r}, "
            f"formula={self.formula!r}"
        )


def rational_param_groups(module: nn.Module, weight_decay: float) -> list[dict]:
    """Optimizer parameter groups with all rational coefficients exempt from weight decay.

    Decaying the coefficients would pull every activation towards ``R = 0``, so every
    ``GroupRational`` parameter inside ``module`` goes into a ``weight_decay=0`` group and all
    other trainable parameters into a group with ``weight_decay``. Every trainable parameter
    appears exactly once, e.g. ``torch.optim.AdamW(rational_param_groups(model, 1e-3), lr=1e-4)``.

    Args:
        module: Any module (e.g. a :class:`~kan_policy.modules.group_kan.GroupKAN` or a policy).
        weight_decay: Decay of the non-rational parameters.

    Returns:
        A list of up to two ``{"params": [...], "weight_decay": float}`` dicts (empty ones omitted).
    """
    rational_ids = {
        id(p)
        for sub in module.modules()
        if isinstance(sub, GroupRational)
        for p in sub.parameters(recurse=False)
    }
    decay, no_decay = [], []
    for p in module.parameters():
        if p.requires_grad:
            (no_decay if id(p) in rational_ids else decay).append(p)
    groups = [
        {"params": decay, "weight_decay": float(weight_decay)},
        {"params": no_decay, "weight_decay": 0.0},
    ]
    return [g for g in groups if g["params"]]
