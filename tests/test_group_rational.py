import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from kan_policy.modules.group_rational import GroupRational, rational_param_groups
from kan_policy.modules.lazy_compile import set_compile_enabled

pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")


def reference(x, numerator, denominator, formula):
    """Channel-by-channel evaluation with explicit power sums (no Horner, no grouping views)."""
    x = x.double()
    groups = numerator.shape[0]
    width = x.shape[-1] // groups
    out = torch.empty_like(x)
    for d in range(x.shape[-1]):
        a, b = numerator[d // width].double(), denominator[d // width].double()
        xd = x[..., d]
        p = sum(a[i] * xd**i for i in range(a.numel()))
        if formula == "paper":
            q = 1 + (sum(b[j - 1] * xd**j for j in range(1, b.numel() + 1))).abs()
        else:
            q = 1 + sum(b[j - 1].abs() * xd.abs() ** j for j in range(1, b.numel() + 1))
        out[..., d] = p / q
    return out


def randomise(module, seed=0):
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        module.numerator.copy_(torch.randn(module.numerator.shape, generator=generator) * 0.5)
        module.denominator.copy_(torch.randn(module.denominator.shape, generator=generator))


@pytest.mark.parametrize("formula", ["paper", "kat_kernel"])
def test_matches_formula_per_group(formula):
    module = GroupRational(num_groups=4, formula=formula)
    randomise(module)
    x = torch.randn(3, 5, 16) * 2
    assert torch.allclose(
        module(x).double(), reference(x, module.numerator, module.denominator, formula), atol=1e-5
    )


def test_groups_share_coefficients_only_within_a_group():
    module = GroupRational(num_groups=4)
    randomise(module)
    x = torch.randn(10, 16)
    before = module(x)
    with torch.no_grad():
        module.numerator[1, 2] += 0.3
        module.denominator[1, 0] -= 0.2
    changed = (module(x) - before).abs().amax(0) > 0
    assert changed.tolist() == [False] * 4 + [True] * 4 + [False] * 8


@pytest.mark.parametrize("formula", ["paper", "kat_kernel"])
@pytest.mark.parametrize(
    ("init", "target"), [("gelu", nn.functional.gelu), ("swish", nn.functional.silu)]
)
def test_inits_fit_their_target(formula, init, target):
    module = GroupRational(num_groups=2, init=init, formula=formula).double()
    x = torch.linspace(-3, 3, 6001, dtype=torch.float64).unsqueeze(-1).expand(-1, 2)
    assert (module(x) - target(x)).abs().max() <= 0.02


@pytest.mark.parametrize("formula", ["paper", "kat_kernel"])
def test_identity_init_is_exact(formula):
    module = GroupRational(num_groups=2, init="identity", formula=formula)
    x = torch.randn(50, 6) * 10
    assert torch.equal(module(x), x)


# kat_kernel's gelu init has b_4 ~ 0, a kink of |b_4| where finite differences cannot agree.
@pytest.mark.parametrize(
    ("formula", "init"), [("paper", "gelu"), ("paper", "random"), ("kat_kernel", "random")]
)
def test_gradcheck_float64(formula, init):
    module = GroupRational(num_groups=2, init="gelu", formula=formula).double()
    if init == "random":
        randomise(module, seed=3)
        module.double()
    x = (torch.randn(3, 4, dtype=torch.float64) * 1.5).requires_grad_()

    def fn(x, num, den):
        return torch.func.functional_call(module, {"numerator": num, "denominator": den}, x)

    assert torch.autograd.gradcheck(fn, (x, module.numerator, module.denominator))


@pytest.mark.parametrize("formula", ["paper", "kat_kernel"])
def test_identity_init_coefficients_all_move_after_one_step(formula):
    module = GroupRational(num_groups=2, init="identity", formula=formula)
    before = [p.detach().clone() for p in module.parameters()]
    optimizer = torch.optim.Adam(module.parameters(), lr=1e-2)
    x = torch.randn(64, 4)
    (module(x) - torch.tanh(x)).square().mean().backward()
    assert module.denominator.grad.abs().min() > 0
    optimizer.step()
    for old, new in zip(before, module.parameters()):
        assert (old != new).all()


@pytest.mark.parametrize("formula", ["paper", "kat_kernel"])
@pytest.mark.parametrize("scale", [1e4, 1e30])
def test_large_inputs_stay_finite(formula, scale):
    module = GroupRational(num_groups=2, formula=formula)
    randomise(module, seed=5)
    x = (torch.randn(8, 4) * scale).requires_grad_()
    y = module(x)
    y.sum().backward()
    for tensor in (y, x.grad, module.numerator.grad, module.denominator.grad):
        assert torch.isfinite(tensor).all()


def test_half_precision_keeps_dtype():
    module = GroupRational(num_groups=2)
    x = torch.randn(4, 4)
    assert module(x.bfloat16()).dtype == torch.bfloat16
    assert torch.allclose(module(x.bfloat16()).float(), module(x.bfloat16().float()), atol=1e-2)


def test_param_groups_exempt_rationals_from_weight_decay():
    model = nn.Sequential(nn.Linear(4, 8), GroupRational(num_groups=2), nn.Linear(8, 2))
    groups = rational_param_groups(model, weight_decay=0.1)
    rational = {id(p) for p in model[1].parameters()}
    assert sorted(id(p) for g in groups for p in g["params"]) == sorted(
        id(p) for p in model.parameters()
    )
    for group in groups:
        expected = 0.0 if id(group["params"][0]) in rational else 0.1
        assert group["weight_decay"] == expected
        assert len({id(p) in rational for p in group["params"]}) == 1
    torch.optim.AdamW(groups, lr=1e-3)


def test_tensordict_module():
    module = TensorDictModule(GroupRational(num_groups=2), in_keys=["x"], out_keys=["y"])
    td = module(TensorDict({"x": torch.randn(3, 4)}, batch_size=[3]))
    assert td["y"].shape == (3, 4)


def test_bad_input():
    with pytest.raises(ValueError, match="num_groups"):
        GroupRational(num_groups=3)(torch.randn(2, 8))
    with pytest.raises(ValueError, match="num_groups"):
        GroupRational(num_groups=0)
    with pytest.raises(ValueError, match="init"):
        GroupRational(init="relu")
    with pytest.raises(ValueError, match="formula"):
        GroupRational(formula="cuda")
    with pytest.raises(ValueError, match="order"):
        GroupRational(order=(5,))
    with pytest.raises(ValueError, match="order"):
        GroupRational(order=(3, 2))
    with pytest.raises(ValueError, match="num_groups"):
        GroupRational(num_groups=2)(torch.tensor(1.0))
    with pytest.raises(TypeError, match="floating"):
        GroupRational(num_groups=2)(torch.ones(2, 4, dtype=torch.int64))


@pytest.mark.slow
def test_compiled_equals_eager():
    module = GroupRational(num_groups=4)
    randomise(module, seed=7)
    x = torch.randn(6, 16, requires_grad=True)
    eager = module(x)
    eager_grads = torch.autograd.grad(eager.square().sum(), (x, *module.parameters()))
    previous = set_compile_enabled(True)
    try:
        compiled = module(x)
        compiled_grads = torch.autograd.grad(compiled.square().sum(), (x, *module.parameters()))
    finally:
        set_compile_enabled(previous)
    assert torch.allclose(compiled, eager, atol=1e-5)
    for c, e in zip(compiled_grads, eager_grads):
        assert torch.allclose(c, e, rtol=1e-4, atol=1e-4)
