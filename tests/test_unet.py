import math

import pytest
import torch
from tiny_training import denoiser_inputs as _inputs
from torch import nn

from kan_policy.modules.conditional_unet1d import ConditionalUnet1D
from kan_policy.modules.denoiser_factory import count_parameters, make_denoiser
from kan_policy.modules.emb_kan import EmbKAN, EmbKANBlock
from kan_policy.modules.group_kan import GroupKAN
from kan_policy.modules.unet_blocks import (
    ConditionalResidualBlock1D,
    Conv1dBlock,
    DiffusionStepEncoder,
    Downsample1d,
    SinusoidalPosEmb,
    Upsample1d,
)
from kan_policy.modules.unet_cores import EmbKANCore, ResidualMidCore

# Tiny widths: fast, but every structural feature (3 levels, FiLM, Emb-KAN stages) is present.
TINY_UNET = {"down_dims": (16, 32, 32), "diffusion_step_embed_dim": 16}
TINY_KP_C = {**TINY_UNET, "embed_dims": (32, 24, 40)}


# Eager KAN kernels (no compile wait) and one thread: see tests/conftest.py.
pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")


def _assert_all_params_get_grads(model, sample, timestep, obs):
    model.zero_grad(set_to_none=True)
    model(sample, timestep, obs).square().mean().backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None]
    assert not missing, f"parameters without gradient: {missing}"
    zero = [n for n, p in model.named_parameters() if not p.grad.abs().sum() > 0]
    assert not zero, f"parameters with an all-zero gradient: {zero}"


# ---------------------------------------------------------------------------------------- blocks


def test_sinusoidal_pos_emb_matches_formula():
    dim = 8
    t = torch.tensor([0.0, 1.0, 37.5])
    emb = SinusoidalPosEmb(dim)(t)
    half = dim // 2
    for b, tb in enumerate(t.tolist()):
        for i in range(half):
            freq = math.exp(-i * math.log(10000) / (half - 1))
            assert emb[b, i].item() == pytest.approx(math.sin(tb * freq), abs=1e-6)
            assert emb[b, half + i].item() == pytest.approx(math.cos(tb * freq), abs=1e-6)


def test_sinusoidal_pos_emb_rejects_odd_dim():
    with pytest.raises(ValueError, match="dim"):
        SinusoidalPosEmb(7)


def test_step_encoder_layout_and_shape():
    enc = DiffusionStepEncoder(256)
    assert [type(m) for m in enc] == [SinusoidalPosEmb, nn.Linear, nn.Mish, nn.Linear]
    assert (enc[1].in_features, enc[1].out_features) == (256, 1024)
    assert (enc[3].in_features, enc[3].out_features) == (1024, 256)
    # Diffusion Policy's step encoder: 256*1024 + 1024 + 1024*256 + 256 parameters.
    assert count_parameters(enc) == 525_568
    assert enc(torch.arange(3)).shape == (3, 256)


def test_conv_block_and_resampling_shapes():
    x = torch.randn(2, 8, 12)
    assert Conv1dBlock(8, 16, 5, n_groups=8)(x).shape == (2, 16, 12)
    assert Downsample1d(8)(x).shape == (2, 8, 6)
    assert Upsample1d(8)(x).shape == (2, 8, 24)
    with pytest.raises(ValueError, match="n_groups"):
        Conv1dBlock(8, 12, 5, n_groups=8)
    with pytest.raises(ValueError, match="kernel_size"):
        Conv1dBlock(8, 16, 4)


@pytest.mark.parametrize("cond_predict_scale", [True, False])
def test_residual_block_film_semantics(cond_predict_scale):
    torch.manual_seed(0)
    block = ConditionalResidualBlock1D(
        4, 8, cond_dim=3, kernel_size=3, n_groups=4, cond_predict_scale=cond_predict_scale
    )
    x, cond = torch.randn(2, 4, 6), torch.randn(2, 3)
    linear = block.cond_encoder[1]
    scale, bias = torch.randn(8), torch.randn(8)
    with torch.no_grad():
        linear.weight.zero_()
        linear.bias.copy_(torch.cat((scale, bias)) if cond_predict_scale else bias)
    h = block.blocks[0](x)
    h = scale[:, None] * h + bias[:, None] if cond_predict_scale else h + bias[:, None]
    expected = block.blocks[1](h) + block.residual_conv(x)
    torch.testing.assert_close(block(x, cond), expected)
    assert isinstance(block.residual_conv, nn.Conv1d)
    assert isinstance(ConditionalResidualBlock1D(8, 8, 3, n_groups=4).residual_conv, nn.Identity)


# ---------------------------------------------------------------------------------------- DP-C


@pytest.mark.parametrize(
    ("down_dims", "expected"),
    [((256, 512, 1024), 65_783_298), ((64, 128, 256), 5_412_162)],
)
def test_dp_c_parameter_count_matches_diffusion_policy(down_dims, expected):
    # DP's ConditionalUnet1D, Push-T low-dim: input 2, global cond 40, k5, FiLM, dsed 256
    with torch.device("meta"):
        model = ConditionalUnet1D(2, 20, 2, down_dims=down_dims)
    assert count_parameters(model) == expected


@pytest.mark.parametrize(
    ("horizon", "action_dim", "n_obs_steps", "obs_dim"), [(16, 2, 2, 20), (8, 7, 1, 5)]
)
@pytest.mark.parametrize("name", ["dp_c", "kp_c", "dp_c_groupkan"])
def test_unet_variants_forward_shape_and_grads(name, horizon, action_dim, n_obs_steps, obs_dim):
    torch.manual_seed(0)
    overrides = dict(TINY_KP_C if name == "kp_c" else TINY_UNET)
    if name == "dp_c_groupkan":
        overrides["head_num_groups"] = 1 if action_dim % 2 else 2
    model = make_denoiser(
        name,
        action_dim=action_dim,
        obs_dim=obs_dim,
        n_obs_steps=n_obs_steps,
        horizon=horizon,
        overrides=overrides,
    )
    sample, timestep, obs = _inputs(3, horizon, action_dim, n_obs_steps, obs_dim)
    out = model(sample, timestep, obs)
    assert out.shape == (3, horizon, action_dim)
    assert out.dtype == torch.float32
    _assert_all_params_get_grads(model, sample, timestep, obs)


def test_unet_scalar_timestep_broadcasts():
    torch.manual_seed(0)
    model = ConditionalUnet1D(2, 3, 2, down_dims=(8, 16), n_groups=4, diffusion_step_embed_dim=8)
    sample, _, obs = _inputs(3, 8, 2, 2, 3)
    expected = model(sample, torch.full((3,), 7), obs)
    torch.testing.assert_close(model(sample, 7, obs), expected)
    torch.testing.assert_close(model(sample, torch.tensor(7.0), obs), expected)


def test_unet_uses_timestep_and_obs():
    torch.manual_seed(0)
    model = ConditionalUnet1D(2, 3, 2, down_dims=(8, 16), n_groups=4, diffusion_step_embed_dim=8)
    sample, timestep, obs = _inputs(2, 8, 2, 2, 3)
    out = model(sample, timestep, obs)
    assert not torch.allclose(out, model(sample, timestep + 10, obs))
    assert not torch.allclose(out, model(sample, timestep, obs + 1))


def test_unet_rejects_bad_inputs():
    model = ConditionalUnet1D(2, 3, 2, down_dims=(8, 16), n_groups=4, diffusion_step_embed_dim=8)
    sample, timestep, obs = _inputs(2, 8, 2, 2, 3)
    with pytest.raises(ValueError, match="divisible"):
        model(sample[:, :7], timestep, obs)
    with pytest.raises(ValueError, match="sample"):
        model(sample[..., :1], timestep, obs)
    with pytest.raises(ValueError, match="obs"):
        model(sample, timestep, obs[:, :1])
    with pytest.raises(ValueError, match="timestep"):
        model(sample, timestep[:1], obs)
    with pytest.raises(TypeError, match="sample"):
        model(sample.long(), timestep, obs)


def test_dp_c_core_is_two_residual_blocks():
    model = make_denoiser(
        "dp_c", action_dim=2, obs_dim=20, n_obs_steps=2, horizon=16, overrides=TINY_UNET
    )
    assert isinstance(model.core, ResidualMidCore)
    assert len(model.core.blocks) == 2
    assert not any(isinstance(m, (EmbKAN, EmbKANBlock)) for m in model.modules())


# ---------------------------------------------------------------------------------------- KP-C


def test_kp_c_contains_emb_kan_stages():
    model = make_denoiser(
        "kp_c", action_dim=2, obs_dim=20, n_obs_steps=2, horizon=16, overrides=TINY_KP_C
    )
    assert isinstance(model.core, EmbKANCore)
    assert sum(isinstance(m, EmbKAN) for m in model.modules()) == 2
    # Two blocks inside the EmbKAN stages, one on the fused decoder features.
    assert sum(isinstance(m, EmbKANBlock) for m in model.modules()) == 3


@pytest.mark.parametrize("length", [1, 2, 3, 4, 5, 7])
def test_emb_kan_core_keeps_shape_for_any_length(length):
    torch.manual_seed(0)
    core = EmbKANCore(16, cond_dim=6, embed_dims=(16, 24, 32), kernel_size=5, n_groups=8)
    out = core(torch.randn(2, 16, length), torch.randn(2, 6))
    assert out.shape == (2, 16, length)


def test_emb_kan_core_matches_its_definition():
    # Independent composition of the documented data flow: explicit per-position token stacking
    # (instead of a transpose) and explicit cropping of each upsampled map to its skip's length.
    torch.manual_seed(0)
    core = EmbKANCore(16, cond_dim=6, embed_dims=(16, 24, 32), kernel_size=5, n_groups=8)
    x, cond = torch.randn(2, 16, 5), torch.randn(2, 6)
    t_skip = core.encoder1(x, cond)
    assert t_skip.shape == (2, 24, 3)
    h = core.encoder2(t_skip, cond)
    assert h.shape == (2, 32, 2)
    h = torch.nn.functional.mish(core.up1(core.decoder1(h, cond)))[:, :, :3]
    fused = torch.cat((h, t_skip), dim=1)
    tokens = torch.stack([fused[:, :, i] for i in range(fused.shape[-1])], dim=1)
    h = core.fusion(tokens, cond)
    expected = torch.nn.functional.mish(core.up2(core.decoder2(h, cond)))[:, :, :5]
    torch.testing.assert_close(core(x, cond), expected)


def test_emb_kan_core_rejects_mismatched_embed_dims():
    with pytest.raises(ValueError, match="embed_dims"):
        EmbKANCore(16, cond_dim=6, embed_dims=(32, 24, 32))


def test_kp_c_conditioning_reaches_output():
    torch.manual_seed(0)
    model = make_denoiser(
        "kp_c", action_dim=2, obs_dim=3, n_obs_steps=2, horizon=8, overrides=TINY_KP_C
    )
    sample, timestep, obs = _inputs(2, 8, 2, 2, 3)
    out = model(sample, timestep, obs)
    assert not torch.allclose(out, model(sample, timestep, obs + 1))


# ---------------------------------------------------------------------------- DP-C + Group-KAN


def test_dp_c_groupkan_applies_group_kan_per_time_step():
    torch.manual_seed(0)
    base = make_denoiser(
        "dp_c", action_dim=4, obs_dim=3, n_obs_steps=2, horizon=8, overrides=TINY_UNET
    )
    model = make_denoiser(
        "dp_c_groupkan", action_dim=4, obs_dim=3, n_obs_steps=2, horizon=8, overrides=TINY_UNET
    )
    assert isinstance(model.output_head, GroupKAN)
    missing, unexpected = model.load_state_dict(base.state_dict(), strict=False)
    assert not unexpected
    assert missing and all(k.startswith("output_head.") for k in missing)
    sample, timestep, obs = _inputs(2, 8, 4, 2, 3)
    with torch.no_grad():
        torch.testing.assert_close(
            model(sample, timestep, obs), model.output_head(base(sample, timestep, obs))
        )
