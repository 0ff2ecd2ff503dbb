"""GroupRational: KAT's group-wise rational activation (eq. (10) of the KAN Policy paper)."""

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from kan_policy.modules.lazy_compile import LazyCompiled

FORMULAS = ("paper", "kat_kernel")
INIT_MODES = ("identity", "gelu", "swish")
KAT_NUM_GROUPS = 8  # KAT_Group's default number of groups

# Coefficients (a_0..a_5 ; b_1..b_4) for order (5, 4), least-squares fits on 6001 uniform points
# of [-3, 3] in float64 (linearised start, then Levenberg-Marquardt on the true residual), made
# for THIS module's formulas by recipes/benchmarks/fit_rational_inits.py (rerun it to refit).
# The fit targets are exact (erf) GELU and swish x * sigmoid(x).
FITTED_INITS: dict[str, dict[str, tuple[tuple[float, ...], tuple[float, ...]]]] = {
    "paper": {
        # max |R - GELU| on [-3, 3]: 9.4e-4
        "gelu": (
            (-0.0004224345921, 0.5, 0.4026827924, 0.07366796998, -0.01294750096, -0.003739554527),
            (-1.323468769e-09, -0.1473359388, -3.035887201e-10, 0.007479109082),
        ),
        # max |R - swish|: 1.2e-6
        "swish": (
            (3.253571338e-07, 0.5, 0.2499973668, 0.05326533991, 0.005802643027, 0.0002751473304),
            (-8.793615605e-11, 0.1065306799, -8.529299555e-12, 0.0005502946614),
        ),
    },
    "kat_kernel": {
        # max |R - GELU|: 3.1e-3
        "gelu": (
            (
                -0.0009009010885,
                0.5002345402,
                0.4069403826,
                0.1084613925,
                0.01066576733,
                4.86062627e-4,
            ),
            (0.006690795407, 0.2059593718, 0.005804883505, -4.228876061e-19),
        ),
        # max |R - swish|: 8.8e-7
        "swish": (
            (
                4.584266308e-07,
                0.5000000643,
                0.2499967046,
                0.05325084618,
                0.005795950832,
                2.74263028e-4,
            ),
            (-1.827870118e-07, 0.1065016271, 1.085258652e-10, 0.0005485281149),
        ),
    },
}


# Where the fitted "gelu" init stays within GELU_INIT_TOLERANCE of exact GELU (float64, measured
# on a 1e-4 grid, rounded inward to 0.01; tests/test_kan_module_conventions.py keeps these, the
# class docstring and the README true).
GELU_INIT_TOLERANCE = 1e-2
GELU_INIT_RANGES = {"paper": (-3.28, 3.28), "kat_kernel": (-3.27, 3.47)}


def _sign_unit_at_zero(u: Tensor) -> Tensor:
    """``sign(u)`` with ``sign(0) := +1``: the subgradient of ``|u|`` used at exactly 0.

    With autograd's ``d|u|/du (0) = 0`` an all-zero denominator (the identity init) would never
    receive a gradient; ``|u|`` itself is unchanged, so the function stays exact.
    """
    return torch.where(u >= 0, 1.0, -1.0).to(u.dtype)


def _safe_input_bound(x: Tensor, numerator: Tensor, denominator: Tensor) -> float:
    """Largest ``|x|`` whose powers up to ``max(m, n)`` leave head-room below the dtype's max."""
    max_power = max(numerator.shape[1] - 1, denominator.shape[1])
    return float(torch.finfo(x.dtype).max) ** (1.0 / (max_power + 1))


def _horner(coeffs: Tensor, x: Tensor) -> Tensor:
    """``sum_i coeffs[:, i] x^i`` per group; coeffs (g, c), x (M, g, D)."""
    out = coeffs[:, -1:]
    for i in range(coeffs.shape[1] - 2, -1, -1):
        out = out * x + coeffs[:, i : i + 1]
    return out


def _derivative_coeffs(coeffs: Tensor) -> Tensor:
    """Coefficients of the derivative of ``sum_i coeffs[:, i] x^i``; shape (g, c - 1)."""
    powers = torch.arange(1, coeffs.shape[1], device=coeffs.device, dtype=coeffs.dtype)
    return coeffs[:, 1:] * powers


def _rational_terms(
    x: Tensor, numerator: Tensor, denominator: Tensor, kat_kernel: bool
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """Clamped input, the power base, numerator value, ``Q`` inner value and denominator."""
    bound = _safe_input_bound(x, numerator, denominator)
    xc = x.clamp(-bound, bound)
    if kat_kernel:
        base = xc.abs()
        q_inner = _horner(denominator.abs(), base) * base
        den = 1.0 + q_inner
    else:
        base = xc
        q_inner = _horner(denominator, base) * base
        den = 1.0 + q_inner.abs()
    return xc, base, _horner(numerator, xc), q_inner, den


def _rational_forward(
    x: Tensor, numerator: Tensor, denominator: Tensor, kat_kernel: bool
) -> Tensor:
    _, _, p, _, den = _rational_terms(x, numerator, denominator, kat_kernel)
    return p / den


def _power_sums(weights: Tensor, base: Tensor, count: int, first_power: int) -> Tensor:
    """Per-group ``sum_{M, D} weights * base^j`` for ``count`` powers from ``first_power``."""
    term = weights if first_power == 0 else weights * base
    sums = []
    for j in range(count):
        if j > 0:
            term = term * base
        # Column sums over M first keep the inner (g, D) block vectorised when compiled.
        sums.append(term.sum(0).sum(-1))
    return torch.stack(sums, dim=-1)


def _rational_backward(
    x: Tensor, grad: Tensor, numerator: Tensor, denominator: Tensor, kat_kernel: bool
) -> tuple[Tensor, Tensor, Tensor]:
    xc, base, p, q_inner, den = _rational_terms(x, numerator, denominator, kat_kernel)
    dp = _horner(_derivative_coeffs(numerator), xc)
    if kat_kernel:
        dden = _horner(_derivative_coeffs(F.pad(denominator.abs(), (1, 0))), base) * torch.sign(xc)
        den_sign = None
    else:
        den_sign = _sign_unit_at_zero(q_inner)
        dden = _horner(_derivative_coeffs(F.pad(denominator, (1, 0))), base) * den_sign
    w = grad / den
    y = p / den
    inside = x.abs() <= _safe_input_bound(x, numerator, denominator)
    dx = w * (dp - y * dden) * inside
    grad_num = _power_sums(w, xc, numerator.shape[1], 0)
    v = -w * y if kat_kernel else -w * y * den_sign
    grad_den = _power_sums(v, base, denominator.shape[1], 1)
    if kat_kernel:
        grad_den = grad_den * _sign_unit_at_zero(denominator)
    return dx, grad_num, grad_den


_RATIONAL_FORWARD = LazyCompiled(_rational_forward)
_RATIONAL_BACKWARD = LazyCompiled(_rational_backward)


class _GroupRationalFunction(torch.autograd.Function):
    """Group rational on ``(M, g, D)`` with an analytic backward (one fused pass when compiled).

    ``forward`` + ``setup_context`` form with a generated vmap rule, so ``torch.func`` transforms
    (``vmap``, ``grad``, ``jacrev``) compose with it. The backward is written in torch ops: a
    plain ``backward()`` runs its compiled version; when autograd records it (``create_graph=True``
    or nested ``torch.func.grad``) it runs eagerly, so double backward is exact.
    """

    generate_vmap_rule = True

    @staticmethod
    def forward(x: Tensor, numerator: Tensor, denominator: Tensor, kat_kernel: bool) -> Tensor:
        return _RATIONAL_FORWARD(x, numerator, denominator, kat_kernel)

    @staticmethod
    def setup_context(ctx, inputs: tuple, output: Tensor) -> None:
        x, numerator, denominator, kat_kernel = inputs
        ctx.save_for_backward(x, numerator, denominator)
        ctx.kat_kernel = kat_kernel

    @staticmethod
    def backward(ctx, grad: Tensor) -> tuple[Tensor | None, ...]:
        x, numerator, denominator = ctx.saved_tensors
        # Grad mode is on here only if this backward is itself differentiated; the compiled
        # kernel has no backward of its own, the eager ops do.
        backward = _rational_backward if torch.is_grad_enabled() else _RATIONAL_BACKWARD
        dx, grad_num, grad_den = backward(
            x, grad.contiguous(), numerator, denominator, ctx.kat_kernel
        )
        return dx, grad_num, grad_den, None


def group_rational_function(
    x: Tensor, numerator: Tensor, denominator: Tensor, kat_kernel: bool
) -> Tensor:
    """The group rational ``R(x)`` in plain differentiable torch ops (the reference formula).

    Same values as :class:`GroupRational` (which adds a fused analytic backward); usable with
    any autograd mode (e.g. ``torch.func.jacfwd`` in the init-fitting script). Note that here
    autograd's ``d|u|/du (0) = 0`` applies.

    Args:
        x: Inputs, channels last, shape ``(..., C)`` with ``C % g == 0``.
        numerator: ``a_0 .. a_m`` per group, shape ``(g, m + 1)``.
        denominator: ``b_1 .. b_n`` per group, shape ``(g, n)``.
        kat_kernel: ``Q = 1 + sum_j |b_j| |x|^j`` if true, else ``Q = 1 + |sum_j b_j x^j|``.

    Returns:
        ``R(x)``, shape of ``x``.
    """
    groups = numerator.shape[0]
    xg = x.reshape(-1, groups, x.shape[-1] // groups)
    return _rational_forward(xg, numerator, denominator, kat_kernel).reshape(x.shape)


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

    The ``"gelu"`` init is GELU only near the origin: within 1e-2 of exact GELU on
    [-3.28, 3.28] (``formula="paper"``) or [-3.27, 3.47] (``"kat_kernel"``); beyond, the two
    drift apart fast (paper formula: ``R(5) = 1.0``, ``R(10) = -6.3``), so feed it normalised
    inputs (KP-T's head sits after the transformer's final LayerNorm). The swish fit shares the
    limitation (both tails of an order-(5, 4) rational grow with the same slope ``a_5 / |b_4|``).

    Works with ``torch.func`` (``vmap``, ``grad``, ``jacrev``, ``functional_call``) and
    ``torch.compile(fullgraph=True)``; double backward is exact (no forward-mode AD: ``jvp``/
    ``jacfwd`` raise). Follows the factory-kwarg convention (``device=``, ``dtype=``, meta device,
    ``to_empty`` + ``reset_parameters``).

    Args:
        num_groups: Number of channel groups ``g``.
        order: ``(m, n)``: degrees of numerator and denominator.
        init: ``"identity"``, ``"gelu"`` or ``"swish"`` (coefficients fitted for ``formula`` on
            [-3, 3]; see ``FITTED_INITS``).
        formula: ``"paper"`` or ``"kat_kernel"``.
        device: Device of the coefficients.
        dtype: Floating dtype of the coefficients (computation is at least float32).

    Attributes:
        numerator: ``(g, m + 1)``, coefficients ``a_0 .. a_m``.
        denominator: ``(g, n)``, coefficients ``b_1 .. b_n``.
    """

    def __init__(
        self,
        num_groups: int = KAT_NUM_GROUPS,
        order: tuple[int, int] = (5, 4),
        init: str = "gelu",
        formula: str = "paper",
        *,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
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
        m, n = self.order
        factory = {"device": device, "dtype": dtype}
        self.numerator = nn.Parameter(torch.empty(num_groups, m + 1, **factory))
        self.denominator = nn.Parameter(torch.empty(num_groups, n, **factory))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Set every group's coefficients to the ``init`` mode's (no-op on the meta device)."""
        num, den = initial_coefficients(self.init, self.formula, self.order)
        with torch.no_grad():
            self.numerator.copy_(torch.tensor(num).expand_as(self.numerator))
            self.denominator.copy_(torch.tensor(den).expand_as(self.denominator))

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
        groups = self.num_groups
        xg = x.to(compute_dtype).reshape(-1, groups, x.shape[-1] // groups).contiguous()
        out = _GroupRationalFunction.apply(
            xg,
            self.numerator.to(compute_dtype),
            self.denominator.to(compute_dtype),
            self.formula == "kat_kernel",
        )
        return out.reshape(x.shape).to(x.dtype)

    def extra_repr(self) -> str:
        """Constructor settings shown by ``print(module)``."""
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
