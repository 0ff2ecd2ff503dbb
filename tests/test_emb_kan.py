import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from kan_policy.modules.emb_kan import EmbKAN, EmbKANBlock, OverlapPatchEmbed1d

pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")


@pytest.mark.parametrize(
    ("length", "kernel_size", "stride"), [(16, 3, 2), (4, 3, 2), (2, 3, 2), (1, 3, 2), (9, 5, 3)]
)
def test_output_shape_follows_eq4(length, kernel_size, stride):
    module = EmbKAN(6, 10, cond_dim=7, kernel_size=kernel_size, stride=stride)
    patches = math.floor((length + 2 * (kernel_size // 2) - kernel_size) / stride) + 1
    out = module(torch.randn(3, 6, length), torch.randn(3, 7))
    assert out.shape == (3, 10, patches)
    assert module.patch_embed.num_patches(length) == patches


def test_patch_embed_is_layernormed_conv_tokens():
    embed = OverlapPatchEmbed1d(4, 6)
    x = torch.randn(2, 4, 8)
    tokens = embed(x)
    conv = nn.functional.conv1d(x, embed.proj.weight, embed.proj.bias, stride=2, padding=1)
    expected = nn.functional.layer_norm(
        conv.transpose(1, 2), (6,), embed.norm.weight, embed.norm.bias
    )
    assert torch.allclose(tokens, expected, atol=1e-6)


def test_block_is_film_of_layernormed_kan_with_transpose():
    torch.manual_seed(0)
    block = EmbKANBlock(dim=6, cond_dim=3)
    tokens, cond = torch.randn(2, 4, 6), torch.randn(2, 3)
    linear = block.cond_encoder[1]
    embed = linear(nn.functional.mish(cond))
    scale, shift = embed[:, :6], embed[:, 6:]
    inner = block.norm(block.kan(block.norm(tokens)))  # (B, L, D)
    expected = scale[:, :, None] * inner.permute(0, 2, 1) + shift[:, :, None]
    assert torch.allclose(block(tokens, cond), expected, atol=1e-6)


def test_time_axis_is_not_scrambled():
    block = EmbKANBlock(dim=6, cond_dim=3)
    tokens, cond = torch.randn(1, 4, 6), torch.randn(1, 3)
    before = block(tokens, cond)
    tokens[0, 2] += 1.0
    changed = (block(tokens, cond) - before).abs().amax(dim=1)[0] > 0  # per time step
    assert changed.tolist() == [False, False, True, False]


def test_film_conditioning_changes_the_output():
    module = EmbKAN(4, 8, cond_dim=5)
    x = torch.randn(2, 4, 8)
    cond = torch.randn(2, 5)
    other = cond.clone()
    other[1] += 1.0
    a, b = module(x, cond), module(x, other)
    assert torch.equal(a[0], b[0])
    assert not torch.allclose(a[1], b[1])


def test_gradcheck_float64():
    torch.manual_seed(1)
    module = EmbKAN(2, 4, cond_dim=3).double()
    x = torch.randn(2, 2, 4, dtype=torch.float64, requires_grad=True)
    cond = torch.randn(2, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(module, (x, cond))


def test_tensordict_module():
    module = TensorDictModule(EmbKAN(4, 8, cond_dim=5), in_keys=["x", "cond"], out_keys=["y"])
    td = TensorDict({"x": torch.randn(3, 4, 6), "cond": torch.randn(3, 5)}, batch_size=[3])
    assert module(td)["y"].shape == (3, 8, 3)


def test_bad_input():
    module = EmbKAN(4, 8, cond_dim=5)
    with pytest.raises(ValueError, match="in_channels"):
        module(torch.randn(2, 3, 8), torch.randn(2, 5))
    with pytest.raises(ValueError, match="in_channels"):
        module(torch.randn(4, 8), torch.randn(2, 5))
    with pytest.raises(ValueError, match="cond_dim"):
        module(torch.randn(2, 4, 8), torch.randn(2, 6))
    with pytest.raises(ValueError, match="dim"):
        module.block(torch.randn(2, 8, 4), torch.randn(2, 5))
    with pytest.raises(ValueError, match="stride"):
        OverlapPatchEmbed1d(4, 8, stride=0)
