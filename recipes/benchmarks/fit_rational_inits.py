"""Fit the GroupRational init coefficients (order (5, 4)) to GELU and swish on [-3, 3].

Prints the ``FITTED_INITS`` table of ``kan_policy/modules/group_rational.py`` and the max error
of every fit. Method: 6001 uniform points on [-3, 3] in float64; a linearised least-squares start
(``P(x) - f(x) Q(x) = f(x)`` with the absolute values dropped), then Levenberg-Marquardt on the
true residual ``R(x) - f(x)`` of the module's own formula (several starts, best kept).

Usage: ``python recipes/benchmarks/fit_rational_inits.py``
"""

import torch
import torch.nn.functional as F

from kan_policy.modules.group_rational import FORMULAS, group_rational_function

TARGETS = {"gelu": F.gelu, "swish": F.silu}
M, N = 5, 4


def _rational(params: torch.Tensor, x: torch.Tensor, kat_kernel: bool) -> torch.Tensor:
    return group_rational_function(
        x.unsqueeze(-1), params[: M + 1].unsqueeze(0), params[M + 1 :].unsqueeze(0), kat_kernel
    ).squeeze(-1)


def _linearised_start(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    powers_a = torch.stack([x**i for i in range(M + 1)], dim=-1)
    powers_b = torch.stack([x**j for j in range(1, N + 1)], dim=-1)
    design = torch.cat([powers_a, -y.unsqueeze(-1) * powers_b], dim=-1)
    return torch.linalg.lstsq(design, y.unsqueeze(-1)).solution.squeeze(-1)


def _levenberg_marquardt(
    params: torch.Tensor, x: torch.Tensor, y: torch.Tensor, kat_kernel: bool, steps: int = 300
) -> torch.Tensor:
    def residual(p: torch.Tensor) -> torch.Tensor:
        return _rational(p, x, kat_kernel) - y

    damping = 1e-3
    cost = residual(params).square().sum()
    for _ in range(steps):
        jac = torch.func.jacfwd(residual)(params)
        r = residual(params)
        hess = jac.T @ jac
        grad = jac.T @ r
        step = torch.linalg.solve(hess + damping * torch.diag(hess.diag() + 1e-12), -grad)
        trial = params + step
        trial_cost = residual(trial).square().sum()
        if trial_cost < cost:
            params, cost, damping = trial, trial_cost, max(damping / 3, 1e-12)
        else:
            damping *= 4
    return params


def fit(target: str, formula: str) -> tuple[torch.Tensor, float]:
    """Best order-(5, 4) fit of ``target`` under ``formula``; returns (params, max |error|)."""
    x = torch.linspace(-3.0, 3.0, 6001, dtype=torch.float64)
    y = TARGETS[target](x)
    kat_kernel = formula == "kat_kernel"
    generator = torch.Generator().manual_seed(0)
    starts = [_linearised_start(x, y)]
    starts += [starts[0] + 0.05 * torch.randn(M + N + 1, generator=generator) for _ in range(4)]
    best, best_err = None, float("inf")
    for start in starts:
        params = _levenberg_marquardt(start, x, y, kat_kernel)
        err = (_rational(params, x, kat_kernel) - y).abs().max().item()
        if err < best_err:
            best, best_err = params, err
    return best, best_err


def main() -> None:
    torch.set_num_threads(1)
    print("FITTED_INITS = {")
    for formula in FORMULAS:
        print(f'    "{formula}": {{')
        for target in TARGETS:
            params, err = fit(target, formula)
            num = ", ".join(f"{v:.10g}" for v in params[: M + 1].tolist())
            den = ", ".join(f"{v:.10g}" for v in params[M + 1 :].tolist())
            print(f'        "{target}": (({num}), ({den})),  # max |error| {err:.2e}')
        print("    },")
    print("}")


if __name__ == "__main__":
    main()
