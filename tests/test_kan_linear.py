import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import MLP

from kan_policy.modules.kan_linear import KANLinear
from kan_policy.modules.lazy_compile import set_compile_enabled

pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")


def cox_de_boor(x: float, knots: list[float], j: int, k: int) -> float:
    """Textbook recursive B-spline N_{j,k}(x) with half-open order-0 intervals."""
    if k == 0:
        return 1.0 if knots[j] <= x < knots[j + 1] else 0.0
    left = (x - knots[j]) / (knots[j + k] - knots[j]) * cox_de_boor(x, knots, j, k - 1)
    right = (
        (knots[j + k + 1] - x)
        / (knots[j + k + 1] - knots[j + 1])
        * cox_de_boor(x, knots, j + 1, k - 1)
    )
    return left + right


def reference_basis(x: torch.Tensor, grid: torch.Tensor, k: int) -> torch.Tensor:
    """(..., in) -> (..., in, G + k) with cox_de_boor on each feature's own knots."""
    flat = x.reshape(-1, x.shape[-1])
    out = torch.zeros(*flat.shape, grid.shape[1] - 1 - k, dtype=torch.float64)
    for n in range(flat.shape[0]):
        for i in range(flat.shape[1]):
            knots = grid[i].tolist()
            for j in range(out.shape[-1]):
                out[n, i, j] = cox_de_boor(float(flat[n, i]), knots, j, k)
    return out.reshape(*x.shape, -1)


def probe_points(lo: float, hi: float, grid_size: int, k: int) -> torch.Tensor:
    h = (hi - lo) / grid_size
    knots = [lo + (m - k) * h for m in range(grid_size + 2 * k + 1)]
    inside = torch.linspace(lo - (k + 1.5) * h, hi + (k + 1.5) * h, 97).tolist()
    return torch.tensor(knots + inside + [lo - 50.0, hi + 50.0], dtype=torch.float64)


@pytest.mark.parametrize("spline_order", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_basis_equals_cox_de_boor(spline_order, dtype):
    layer = KANLinear(2, 1, grid_size=4, spline_order=spline_order, grid_range=(-1.5, 0.5))
    layer = layer.to(dtype)
    pts = probe_points(-1.5, 0.5, 4, spline_order)
    x = torch.stack([pts, pts.flip(0)], dim=-1)  # (P, 2)
    ref = reference_basis(x.to(dtype).double(), layer.grid.double(), spline_order)
    got = layer.b_splines(x.to(dtype)).double()
    assert got.shape == (x.shape[0], 2, 4 + spline_order)
    assert (got - ref).abs().max() <= 1e-6 * ref.abs().max()


@pytest.mark.parametrize("spline_order", [1, 3, 5])
def test_basis_partition_of_unity_inside_and_zero_outside(spline_order):
    layer = KANLinear(3, 2, grid_size=5, spline_order=spline_order, dtype=torch.float64)
    inside = torch.rand(200, 3, dtype=torch.float64) * 2 - 1
    sums = layer.b_splines(inside).sum(-1)
    assert torch.allclose(sums, torch.ones_like(sums), atol=1e-12)
    h = 2 / 5
    outside = torch.tensor(
        [[-1 - spline_order * h - 1e-9, 1 + spline_order * h, 7.0]], dtype=torch.float64
    )
    assert layer.b_splines(outside).abs().max() <= 1e-12


@pytest.mark.parametrize("spline_order", [1, 4])
def test_forward_equals_explicit_sum_for_any_leading_shape(spline_order):
    torch.manual_seed(0)
    layer = KANLinear(3, 4, spline_order=spline_order, base_activation=nn.Mish)
    layer = layer.double()
    with torch.no_grad():
        layer.spline_weight.normal_(0, 0.5)
    x = torch.randn(2, 5, 3, dtype=torch.float64) * 1.5
    basis = reference_basis(x, layer.grid.double(), spline_order)
    expected = torch.einsum("...i,oi->...o", nn.functional.mish(x), layer.base_weight)
    expected = expected + torch.einsum(
        "...ic,oic,oi->...o", basis, layer.spline_weight, layer.spline_scaler
    )
    expected = expected + layer.bias
    got = layer(x)
    assert got.shape == (2, 5, 4)
    assert torch.allclose(got, expected, atol=1e-12)


def efficient_kan_state_dict(in_f, out_f, grid_size, k, lo, hi):
    h = (hi - lo) / grid_size
    grid = (torch.arange(-k, grid_size + k + 1) * h + lo).expand(in_f, -1).contiguous()
    return {
        "grid": grid,
        "base_weight": torch.randn(out_f, in_f),
        "spline_weight": torch.randn(out_f, in_f, grid_size + k),
        "spline_scaler": torch.randn(out_f, in_f),
    }


def test_efficient_kan_state_dict_loads():
    torch.manual_seed(1)
    state = efficient_kan_state_dict(3, 2, 5, 3, -1.0, 1.0)
    layer = KANLinear(3, 2, bias=False)
    layer.load_state_dict(state, strict=True)
    x = torch.randn(6, 3)
    basis = reference_basis(x.double(), state["grid"].double(), 3)
    expected = nn.functional.silu(x.double()) @ state["base_weight"].double().T
    expected = expected + torch.einsum(
        "nic,oic,oi->no", basis, state["spline_weight"].double(), state["spline_scaler"].double()
    )
    assert torch.allclose(layer(x).double(), expected, atol=1e-5)

    with_bias = KANLinear(3, 2, bias=True)
    with pytest.raises(RuntimeError, match="bias"):
        with_bias.load_state_dict(state, strict=True)
    result = with_bias.load_state_dict(state, strict=False)
    assert result.missing_keys == ["bias"]


def test_loaded_grid_with_other_range_is_used():
    state = efficient_kan_state_dict(2, 1, 5, 3, -3.0, 2.0)
    layer = KANLinear(2, 1, bias=False)
    layer.load_state_dict(state)
    x = torch.tensor([[-2.5, 1.9]], dtype=torch.float32)
    ref = reference_basis(x.double(), state["grid"].double(), 3)
    assert torch.allclose(layer.b_splines(x).double(), ref, atol=1e-6)


def test_non_uniform_grid_is_rejected_on_load():
    state = efficient_kan_state_dict(2, 1, 5, 3, -1.0, 1.0)
    state["grid"][0, 4] += 0.05
    with pytest.raises(ValueError, match="uniform"):
        KANLinear(2, 1, bias=False).load_state_dict(state)


def test_init_follows_efficient_kan():
    torch.manual_seed(2)
    layer = KANLinear(16, 8, grid_size=5, scale_noise=0.1, dtype=torch.float64)
    bound = 1 / math.sqrt(16)
    assert layer.base_weight.abs().max() <= bound
    assert layer.spline_scaler.abs().max() <= bound
    # The spline curves interpolate noise of amplitude scale_noise / G at the inner knots.
    knots = layer.grid[:, 3:-3].T  # (G + 1, in)
    curves = torch.einsum("nic,oic->nio", layer.b_splines(knots), layer.spline_weight)
    assert curves.abs().max() <= 0.5 * 0.1 / 5 + 1e-12
    assert curves.abs().max() > 0.1 * 0.1 / 5


def test_regularization_loss_matches_formula():
    layer = KANLinear(3, 2)
    l1 = layer.spline_weight.detach().abs().mean(-1)
    p = l1 / l1.sum()
    expected = 2.0 * l1.sum() + 0.5 * -(p * p.log()).sum()
    got = layer.regularization_loss(regularize_activation=2.0, regularize_entropy=0.5)
    assert torch.allclose(got, expected)


def test_gradcheck_float64():
    torch.manual_seed(3)
    layer = KANLinear(3, 2, spline_order=3, dtype=torch.float64)
    x = (torch.rand(4, 3, dtype=torch.float64) * 2.4 - 1.2).requires_grad_()
    params = tuple(layer.parameters())

    def fn(x, *p):
        return torch.func.functional_call(layer, dict(zip(dict(layer.named_parameters()), p)), x)

    assert torch.autograd.gradcheck(fn, (x, *params))


def test_works_in_torchrl_mlp_and_tensordict_sequential():
    mlp = MLP(
        in_features=4,
        out_features=3,
        num_cells=[8],
        layer_class=KANLinear,
        activation_class=nn.Identity,
        layer_kwargs={"grid_size": 3, "spline_order": 2},
    )
    assert sum(isinstance(m, KANLinear) for m in mlp.modules()) == 2
    assert mlp(torch.randn(5, 4)).shape == (5, 3)

    seq = TensorDictSequential(
        TensorDictModule(KANLinear(4, 6), in_keys=["obs"], out_keys=["hidden"]),
        TensorDictModule(KANLinear(6, 2), in_keys=["hidden"], out_keys=["action"]),
    )
    td = seq(TensorDict({"obs": torch.randn(7, 4)}, batch_size=[7]))
    assert td["action"].shape == (7, 2)
    td["action"].sum().backward()
    assert seq[0].module.spline_weight.grad is not None


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"grid_range": (1.0, -1.0)}, "grid_range"),
        ({"grid_range": (float("nan"), 1.0)}, "grid_range"),
        ({"grid_range": (0.0,)}, "grid_range"),
        ({"spline_order": 0}, "spline_order"),
        ({"grid_size": 0}, "grid_size"),
    ],
)
def test_bad_construction(kwargs, match):
    with pytest.raises(ValueError, match=match):
        KANLinear(3, 2, **kwargs)


def test_bad_input():
    layer = KANLinear(3, 2)
    with pytest.raises(ValueError, match=r"in_features"):
        layer(torch.randn(4, 5))
    with pytest.raises(ValueError, match=r"in_features"):
        layer(torch.tensor(1.0))
    with pytest.raises(ValueError, match=r"in_features"):
        layer.b_splines(torch.randn(4, 2))


def test_compiled_equals_eager():
    torch.manual_seed(4)
    layer = KANLinear(5, 3, spline_order=4, base_activation=nn.Mish)
    x = torch.randn(16, 5, requires_grad=True)
    eager = layer(x)
    (eager_grad,) = torch.autograd.grad(eager.square().sum(), x)
    previous = set_compile_enabled(True)
    try:
        compiled = layer(x)
        (compiled_grad,) = torch.autograd.grad(compiled.square().sum(), x)
    finally:
        set_compile_enabled(previous)
    assert torch.allclose(compiled, eager, atol=1e-5)
    assert torch.allclose(compiled_grad, eager_grad, atol=1e-5)
