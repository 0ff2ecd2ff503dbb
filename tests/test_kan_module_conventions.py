"""PyTorch module conventions of the KAN modules: factory kwargs (device/dtype), meta-device
construction with ``to_empty`` + ``reset_parameters``, valid defaults, the GELU init's range."""

from pathlib import Path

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
from kan_policy.modules.group_rational import GELU_INIT_RANGES, GELU_INIT_TOLERANCE

pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")

README = Path(__file__).resolve().parents[1] / "README.md"

BUILDERS = {
    "kan_linear": (lambda **kw: KANLinear(4, 3, **kw), [(2, 4)]),
    "group_rational": (lambda **kw: GroupRational(2, **kw), [(2, 4)]),
    "group_kan": (lambda **kw: GroupKAN(8, out_features=3, **kw), [(2, 8)]),
    "emb_kan_block": (lambda **kw: EmbKANBlock(4, 3, **kw), [(2, 3, 4), (2, 3)]),
    "emb_kan": (lambda **kw: EmbKAN(2, 4, 3, **kw), [(2, 2, 6), (2, 3)]),
    "patch_embed": (lambda **kw: OverlapPatchEmbed1d(2, 4, **kw), [(2, 2, 6)]),
}


@pytest.mark.parametrize("name", BUILDERS)
def test_meta_construction_then_to_empty_and_reset_equals_a_fresh_module(name):
    build, _ = BUILDERS[name]
    meta = build(device="meta")
    assert all(t.is_meta for t in (*meta.parameters(), *meta.buffers()))
    torch.manual_seed(0)
    fresh = build()
    materialised = meta.to_empty(device="cpu")
    torch.manual_seed(0)
    materialised.reset_parameters()
    expected = fresh.state_dict()
    for key, value in materialised.state_dict().items():
        assert torch.equal(value, expected[key]), key


@pytest.mark.parametrize("name", BUILDERS)
def test_dtype_factory_kwarg(name):
    build, shapes = BUILDERS[name]
    module = build(dtype=torch.float64)
    assert {t.dtype for t in (*module.parameters(), *module.buffers())} == {torch.float64}
    out = module(*(torch.randn(s, dtype=torch.float64) for s in shapes))
    assert out.dtype == torch.float64 and torch.isfinite(out).all()


@pytest.mark.parametrize("name", BUILDERS)
def test_device_factory_kwarg(name):
    build, _ = BUILDERS[name]
    module = build(device=torch.device("cpu"))
    assert {t.device.type for t in (*module.parameters(), *module.buffers())} == {"cpu"}


def test_group_rational_dtype_kwarg_equals_conversion():
    assert torch.equal(
        GroupRational(4, dtype=torch.float64).numerator, GroupRational(4).double().numerator
    )


@pytest.mark.parametrize(
    ("width", "groups"), [(3, 3), (12, 6), (10, 5), (7, 7), (11, 1), (16, 8), (256, 8)]
)
def test_group_kan_default_groups_are_the_largest_valid_divisor_up_to_8(width, groups):
    block = GroupKAN(width)
    assert block.act1.num_groups == block.act2.num_groups == groups
    assert block(torch.randn(2, width)).shape == (2, width)


def test_group_kan_default_groups_divide_hidden_features_too():
    assert GroupKAN(8, hidden_features=12).act1.num_groups == 4


def test_group_kan_invalid_groups_name_the_valid_values():
    with pytest.raises(ValueError, match=r"valid values: \[1, 2, 3, 6\]"):
        GroupKAN(12, hidden_features=6, num_groups=4)
    with pytest.raises(ValueError, match="num_groups"):
        GroupKAN(8, num_groups=0)


@pytest.mark.parametrize("formula", GELU_INIT_RANGES)
def test_gelu_init_range_is_documented_and_true(formula):
    lo, hi = GELU_INIT_RANGES[formula]
    for text in (GroupRational.__doc__, README.read_text()):
        assert f"[{lo:g}, {hi:g}]" in text
    module = GroupRational(1, formula=formula, dtype=torch.float64)
    inside = torch.linspace(lo, hi, 20001, dtype=torch.float64).unsqueeze(-1)
    error = (module(inside) - nn.functional.gelu(inside)).abs()
    assert error.max() <= GELU_INIT_TOLERANCE
    beyond = torch.tensor([[lo - 0.05], [hi + 0.05]], dtype=torch.float64)
    assert ((module(beyond) - nn.functional.gelu(beyond)).abs() > GELU_INIT_TOLERANCE).all()
