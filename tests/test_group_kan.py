import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from kan_policy.modules.group_kan import GroupKAN
from kan_policy.modules.group_rational import GroupRational, rational_param_groups

pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")


def test_block_order_and_shapes():
    block = GroupKAN(16, hidden_features=24, out_features=5, num_groups=8)
    x = torch.randn(2, 3, 16)
    expected = block.fc2(block.act2(block.fc1(block.act1(x))))
    assert block(x).shape == (2, 3, 5)
    assert torch.equal(block(x), expected)
    assert isinstance(block.act1, GroupRational) and isinstance(block.act2, GroupRational)


def test_inits_identity_then_gelu():
    block = GroupKAN(8, num_groups=4).double()
    x = torch.linspace(-3, 3, 601, dtype=torch.float64).unsqueeze(-1).expand(-1, 8)
    assert torch.equal(block.act1(x), x)
    assert (block.act2(x) - nn.functional.gelu(x)).abs().max() <= 0.02


def test_every_rational_coefficient_changes_after_one_adamw_step():
    torch.manual_seed(0)
    block = GroupKAN(8, out_features=3, num_groups=4)
    rationals = [p for m in (block.act1, block.act2) for p in m.parameters()]
    before = [p.detach().clone() for p in rationals]
    optimizer = torch.optim.AdamW(rational_param_groups(block, weight_decay=1e-2), lr=1e-3)
    x, target = torch.randn(32, 8), torch.randn(32, 3)
    (block(x) - target).square().mean().backward()
    for p in rationals:
        assert p.grad is not None and (p.grad != 0).all()
    optimizer.step()
    for old, new in zip(before, rationals):
        assert (old != new).all()


def test_rational_parameters_are_reachable_by_parameters():
    block = GroupKAN(8, num_groups=4)
    ids = {id(p) for p in block.parameters()}
    for module in (block.act1, block.act2):
        assert id(module.numerator) in ids and id(module.denominator) in ids


def test_gradcheck_float64():
    torch.manual_seed(1)
    block = GroupKAN(4, hidden_features=4, out_features=2, num_groups=2).double()
    # The identity init sits on the kink |0| of the denominator, where the analytic gradient uses
    # the subgradient +1 and finite differences give 0; check away from it.
    with torch.no_grad():
        for module in (block.act1, block.act2):
            module.denominator.normal_(0, 0.3)
    x = torch.randn(3, 4, dtype=torch.float64, requires_grad=True)
    names = [n for n, _ in block.named_parameters()]

    def fn(x, *params):
        return torch.func.functional_call(block, dict(zip(names, params)), x)

    assert torch.autograd.gradcheck(fn, (x, *block.parameters()))


def test_tensordict_module_and_float32():
    module = TensorDictModule(GroupKAN(8, out_features=2, num_groups=4), ["h"], ["out"])
    td = module(TensorDict({"h": torch.randn(5, 8)}, batch_size=[5]))
    assert td["out"].shape == (5, 2) and td["out"].dtype == torch.float32


def test_bad_input():
    with pytest.raises(ValueError, match="num_groups"):
        GroupKAN(10, num_groups=4)
    with pytest.raises(ValueError, match="hidden_features"):
        GroupKAN(8, hidden_features=6, num_groups=4)
    with pytest.raises(ValueError, match="in_features"):
        GroupKAN(8, num_groups=4)(torch.randn(3, 12))
    with pytest.raises(ValueError, match="drop"):
        GroupKAN(8, num_groups=4, drop=1.5)
