"""Every KAN module under torch.func (vmap, grad, jacrev, functional_call), float64 gradcheck and
gradgradcheck, and torch.compile(fullgraph=True): the compositions other TorchRL agents rely on."""

import pytest
import torch
from torch import nn

from kan_policy.modules import (
    EmbKAN,
    EmbKANBlock,
    GroupKAN,
    GroupRational,
    KANLinear,
    OverlapPatchEmbed1d,
)
from kan_policy.modules.group_rational import group_rational_function

pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")


def _randomise_rationals(module: nn.Module, generator: torch.Generator) -> None:
    # Away from the identity init's all-zero denominator, where |u| has a kink that finite
    # differences (gradcheck) cannot agree with.
    for sub in module.modules():
        if isinstance(sub, GroupRational):
            with torch.no_grad():
                sub.denominator.normal_(0, 0.3, generator=generator)


def _case(
    name: str, dtype: torch.dtype = torch.float32
) -> tuple[nn.Module, tuple[torch.Tensor, ...]]:
    """A small module and a batch of inputs for it (batch first in every input)."""
    generator = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    factory = {"dtype": dtype}
    if name == "kan_linear":
        module, shapes = KANLinear(3, 2, **factory), [(4, 3)]
    elif name == "group_rational":
        module, shapes = GroupRational(2, **factory), [(4, 2, 4)]
    elif name == "group_rational_kat_kernel":
        module, shapes = GroupRational(2, formula="kat_kernel", **factory), [(4, 4)]
    elif name == "group_kan":
        module, shapes = GroupKAN(4, 4, 2, num_groups=2, **factory), [(4, 4)]
    elif name == "emb_kan_block":
        module, shapes = (
            EmbKANBlock(4, 3, grid_size=3, spline_order=2, **factory),
            [(2, 3, 4), (2, 3)],
        )
    elif name == "emb_kan":
        module, shapes = (
            EmbKAN(2, 4, 3, grid_size=3, spline_order=2, **factory),
            [(2, 2, 4), (2, 3)],
        )
    elif name == "patch_embed":
        module, shapes = OverlapPatchEmbed1d(2, 4, **factory), [(2, 2, 5)]
    else:
        raise ValueError(name)
    _randomise_rationals(module, generator)
    inputs = tuple(torch.randn(s, generator=generator, dtype=dtype) for s in shapes)
    return module, inputs


CASES = [
    "kan_linear",
    "group_rational",
    "group_rational_kat_kernel",
    "group_kan",
    "emb_kan_block",
    "emb_kan",
    "patch_embed",
]


def _loss(module: nn.Module, params: dict, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
    return torch.func.functional_call(module, params, inputs).square().sum()


@pytest.mark.parametrize("name", CASES)
def test_vmap_equals_batched_call(name):
    module, inputs = _case(name)
    stacked = tuple(torch.stack([x, x.flip(0) * 0.5]) for x in inputs)  # (2, B, ...)
    expected = torch.stack([module(*(x[i] for x in stacked)) for i in range(2)])
    assert torch.allclose(torch.func.vmap(module)(*stacked), expected, atol=1e-6)


@pytest.mark.parametrize("name", CASES)
def test_func_grad_equals_autograd(name):
    module, inputs = _case(name)
    params = {k: v.detach() for k, v in module.named_parameters()}
    grads = torch.func.grad(_loss, argnums=(1, 2))(module, params, inputs)
    leaves = [x.clone().requires_grad_() for x in inputs]
    module(*leaves).square().sum().backward()
    for key, grad in grads[0].items():
        assert torch.allclose(grad, module.get_parameter(key).grad, rtol=1e-5, atol=1e-6), key
    for grad, leaf in zip(grads[1], leaves):
        assert torch.allclose(grad, leaf.grad, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name", CASES)
def test_per_sample_grads_sum_to_the_batch_grad(name):
    """``vmap(grad(...))`` over the batch (per-sample gradients, as in DP-SGD or TorchRL)."""
    module, inputs = _case(name)
    params = {k: v.detach() for k, v in module.named_parameters()}

    def sample_loss(params, *sample):
        return _loss(module, params, tuple(x.unsqueeze(0) for x in sample))

    per_sample = torch.func.vmap(torch.func.grad(sample_loss), in_dims=(None, *[0] * len(inputs)))(
        params, *inputs
    )
    batch = torch.func.grad(_loss, argnums=1)(module, params, inputs)
    for key, grad in per_sample.items():
        assert grad.shape == (inputs[0].shape[0], *params[key].shape)
        assert torch.allclose(grad.sum(0), batch[key], rtol=1e-4, atol=1e-5), key


@pytest.mark.parametrize("name", ["kan_linear", "group_rational", "group_kan"])
def test_jacrev_equals_jacobian(name):
    module, (x,) = _case(name, torch.float64)
    expected = torch.autograd.functional.jacobian(module, x)
    assert torch.allclose(torch.func.jacrev(module)(x), expected)


@pytest.mark.parametrize("name", CASES)
def test_gradcheck_and_gradgradcheck_float64(name):
    module, inputs = _case(name, torch.float64)
    names = [k for k, _ in module.named_parameters()]
    n = len(inputs)

    def fn(*args):
        return torch.func.functional_call(module, dict(zip(names, args[n:])), args[:n])

    args = (*(x.requires_grad_() for x in inputs), *module.parameters())
    assert torch.autograd.gradcheck(fn, args)
    assert torch.autograd.gradgradcheck(fn, args)


def test_group_rational_double_backward_equals_the_reference_formula():
    """``create_graph=True`` gives a differentiable gradient (it used to have no graph)."""
    module = GroupRational(2, dtype=torch.float64)
    x = torch.linspace(-2, 2, 8, dtype=torch.float64).reshape(2, 4).requires_grad_()

    def second_derivative(fn):
        (dx,) = torch.autograd.grad(fn(x).sum(), x, create_graph=True)
        assert dx.requires_grad
        return torch.autograd.grad(dx.sum(), x)[0]

    reference = second_derivative(
        lambda x: group_rational_function(x, module.numerator, module.denominator, False)
    )
    assert torch.allclose(second_derivative(module), reference)


def _compiled_equals_eager(name: str, with_grads: bool) -> None:
    module, inputs = _case(name)
    compiled = torch.compile(module, fullgraph=True)
    if not with_grads:
        with torch.no_grad():
            assert torch.allclose(compiled(*inputs), module(*inputs), atol=1e-5)
        return
    results = []
    for fn in (module, compiled):
        leaves = [x.clone().requires_grad_() for x in inputs]
        out = fn(*leaves)
        grads = torch.autograd.grad(out.square().sum(), (*leaves, *module.parameters()))
        results.append((out, *grads))
    for eager, compiled_value in zip(*results):
        assert torch.allclose(compiled_value, eager, rtol=1e-4, atol=1e-5)


def test_compile_fullgraph_equals_eager_group_rational():
    torch._dynamo.reset()
    _compiled_equals_eager("group_rational", with_grads=False)


@pytest.mark.slow
@pytest.mark.parametrize("name", CASES)
def test_compile_fullgraph_equals_eager_with_gradients(name):
    torch._dynamo.reset()
    _compiled_equals_eager(name, with_grads=True)
