"""Forward+backward timings of the KAN layers against nn.Linear / nn.GELU and a reference.

Cases: (a) x [1024, 256] -> 256, grid 5, order 3, SiLU; (b) the KP-C Emb-KAN shapes
[512, 768] -> 768, [256, 1024] -> 1024, [512, 1536] -> 1536, grid 5, order 4, Mish; (c) the
group rational on [256, 16, 256], 8 groups, against nn.GELU. The reference is a straightforward
efficient-kan-style layer (iterative Cox-de Boor basis + two matmuls) written here. Variants of a
case are timed round-robin so background load hits all alike; each number is the median over
``--iters`` rounds after warm-up (compilation happens during warm-up), of ``out.sum().backward()``
with gradients w.r.t. the input and all parameters.

Usage: ``python recipes/benchmarks/kan_layers.py [--threads N] [--iters 20] [--cases a b c]``
"""

import argparse
import statistics
import time
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

from kan_policy.modules.group_rational import GroupRational
from kan_policy.modules.kan_linear import KANLinear


class EfficientKANReference(nn.Module):
    """Efficient-kan's forward: iterative Cox-de Boor basis, then base and spline matmuls."""

    def __init__(self, layer: KANLinear) -> None:
        super().__init__()
        self.layer = layer

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, in) -> (N, out), the same function as ``self.layer``."""
        layer, grid = self.layer, self.layer.grid
        xe = x.unsqueeze(-1)
        bases = ((xe >= grid[:, :-1]) & (xe < grid[:, 1:])).to(x.dtype)
        for k in range(1, layer.spline_order + 1):
            bases = (xe - grid[:, : -(k + 1)]) / (grid[:, k:-1] - grid[:, : -(k + 1)]) * bases[
                :, :, :-1
            ] + (grid[:, k + 1 :] - xe) / (grid[:, k + 1 :] - grid[:, 1:(-k)]) * bases[:, :, 1:]
        base = F.linear(layer.base_activation(x), layer.base_weight)
        spline = F.linear(
            bases.reshape(x.shape[0], -1),
            layer.scaled_spline_weight.reshape(layer.out_features, -1),
        )
        return base + spline


def fwd_bwd(module: nn.Module, x: torch.Tensor) -> Callable[[], None]:
    """A closure running forward + ``sum().backward()`` and clearing the gradients."""

    def run() -> None:
        module(x).sum().backward()
        x.grad = None
        for p in module.parameters():
            p.grad = None

    return run


def time_round_robin(
    variants: dict[str, Callable[[], None]], iters: int, warmup: int = 3
) -> dict[str, float]:
    """Median seconds per call of every variant, timed interleaved."""
    for run in variants.values():
        for _ in range(warmup):
            run()
    samples: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(iters):
        for name, run in variants.items():
            start = time.perf_counter()
            run()
            samples[name].append(time.perf_counter() - start)
    return {name: statistics.median(values) for name, values in samples.items()}


def kan_case(rows: int, width: int, spline_order: int, act: type[nn.Module], iters: int) -> dict:
    layer = KANLinear(width, width, bias=False, spline_order=spline_order, base_activation=act)
    linear = nn.Linear(width, width)
    x = torch.randn(rows, width, requires_grad=True)
    with torch.no_grad():
        diff = (layer(x) - EfficientKANReference(layer)(x)).abs().max().item()
    times = time_round_robin(
        {
            "nn.Linear": fwd_bwd(linear, x),
            "KANLinear": fwd_bwd(layer, x),
            "reference": fwd_bwd(EfficientKANReference(layer), x),
        },
        iters,
    )
    return {"times": times, "max_abs_diff": diff}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--iters", type=int, default=20)
    parser.add_argument(
        "--cases", nargs="+", choices=("a", "b", "c"), default=["a", "b", "c"], help="cases to run"
    )
    args = parser.parse_args()
    if args.iters < 1 or args.threads < 1:
        parser.error("--iters and --threads must be >= 1")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, {args.threads} thread(s), median of {args.iters} rounds")
    print("fwd+bwd ms".rjust(62))
    header = f"{'case':<34}{'nn.Linear':>10}{'KANLinear':>10}{'reference':>10}"
    print(header + f"{'KAN/Lin':>9}{'ref/KAN':>9}{'max|diff|':>11}")
    cases = [
        ("(a) [1024,256]->256 G5 k3 SiLU", 1024, 256, 3, nn.SiLU),
        ("(b) [512,768]->768 G5 k4 Mish", 512, 768, 4, nn.Mish),
        ("(b) [256,1024]->1024 G5 k4 Mish", 256, 1024, 4, nn.Mish),
        ("(b) [512,1536]->1536 G5 k4 Mish", 512, 1536, 4, nn.Mish),
    ]
    for name, rows, width, order, act in cases:
        if name[1] not in args.cases:
            continue
        result = kan_case(rows, width, order, act, args.iters)
        t = {k: v * 1e3 for k, v in result["times"].items()}
        print(
            f"{name:<34}{t['nn.Linear']:>10.2f}{t['KANLinear']:>10.2f}{t['reference']:>10.2f}"
            f"{t['KANLinear'] / t['nn.Linear']:>9.2f}{t['reference'] / t['KANLinear']:>9.2f}"
            f"{result['max_abs_diff']:>11.1e}",
            flush=True,
        )
    if "c" not in args.cases:
        return
    x = torch.randn(256, 16, 256, requires_grad=True)
    rational, gelu = GroupRational(num_groups=8, init="gelu"), nn.GELU()
    times = time_round_robin(
        {"gelu": fwd_bwd(gelu, x), "rational": fwd_bwd(rational, x)}, max(args.iters, 20)
    )
    ratio = times["rational"] / times["gelu"]
    print(
        f"{'(c) GroupRational [256,16,256] g8':<34}  nn.GELU {times['gelu'] * 1e3:.2f} ms, "
        f"GroupRational {times['rational'] * 1e3:.2f} ms, ratio {ratio:.2f}"
    )


if __name__ == "__main__":
    main()
