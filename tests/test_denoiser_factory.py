import dataclasses
import functools

import pytest
import torch

from kan_policy.modules.conditional_unet1d import ConditionalUnet1D
from kan_policy.modules.denoiser_factory import (
    DENOISERS,
    PRESETS,
    TransformerConfig,
    UNetConfig,
    build_denoiser,
    count_parameters,
    make_denoiser,
    make_denoiser_config,
)
from kan_policy.modules.transformer_denoiser import TransformerDenoiser

PUSHT = {"action_dim": 2, "obs_dim": 20, "n_obs_steps": 2, "horizon": 16}


# Eager KAN kernels (no compile wait) and one thread: see tests/conftest.py.
pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")


# Independent parameter arithmetic (layer formulas, not the modules).
def _linear(i, o, bias=True):
    return i * o + (o if bias else 0)


def _res_block(i, o, cond, k=5):
    convs = _linear(i * k, o) + _linear(o * k, o) + 2 * (2 * o)  # two convs + two GroupNorms
    return convs + _linear(cond, 2 * o) + (_linear(i, o) if i != o else 0)


def _kan_linear(i, o, grid=5, order=4, bias=True):
    return o * i * (grid + order) + 2 * o * i + (o if bias else 0)


def _group_kan(i, hidden, o, groups, numerator=6, denominator=4):
    return _linear(i, hidden) + _linear(hidden, o) + 2 * groups * (numerator + denominator)


@functools.cache
def _model(name, preset, overrides=None):  # overrides: tuple of (field, value) pairs
    # KANLinear fits its initial spline weights with lstsq, which the meta device cannot run.
    device = "cpu" if name in ("kp_c", "dp_t_kanlinear") else "meta"
    with torch.device(device):
        return make_denoiser(name, preset=preset, overrides=dict(overrides or ()), **PUSHT)


def test_denoiser_names_and_presets():
    assert DENOISERS == ("dp_c", "kp_c", "dp_t", "kp_t", "dp_c_groupkan", "dp_t_kanlinear")
    assert set(PRESETS) == set(DENOISERS)
    for name in DENOISERS:
        assert set(PRESETS[name]) == {"paper", "cpu", "tiny"}


@pytest.mark.parametrize("name", DENOISERS)
def test_cpu_presets_build_and_run(name):
    torch.manual_seed(0)
    model = make_denoiser(name, **PUSHT)
    expected_cls = TransformerDenoiser if name.startswith(("dp_t", "kp_t")) else ConditionalUnet1D
    assert isinstance(model, expected_cls)
    out = model(torch.randn(2, 16, 2), torch.tensor([3, 50]), torch.randn(2, 2, 20))
    assert out.shape == (2, 16, 2)


def test_paper_parameter_counts_match_originals():
    # Diffusion Policy's numbers (measured on the original code).
    assert count_parameters(_model("dp_c", "paper")) == 65_783_298
    # Its "small" U-Net (the cpu preset is narrower still: 32-64-128).
    small = (("down_dims", (64, 128, 256)),)
    assert count_parameters(_model("dp_c", "cpu", overrides=small)) == 5_412_162
    assert count_parameters(_model("dp_t", "paper")) == 8_965_122


@pytest.mark.parametrize("preset", ["paper", "cpu"])
def test_head_variant_counts_follow_layer_arithmetic(preset):
    dp_c = count_parameters(_model("dp_c", preset))
    assert count_parameters(_model("dp_c_groupkan", preset)) == dp_c + _group_kan(2, 2, 2, 2)
    n_emb = PRESETS["dp_t"][preset]["n_emb"]
    dp_t = count_parameters(_model("dp_t", preset))
    linear_head = _linear(n_emb, 2)
    assert count_parameters(_model("kp_t", preset)) == (
        dp_t - linear_head + _group_kan(n_emb, n_emb, 2, 8)
    )
    assert count_parameters(_model("dp_t_kanlinear", preset)) == (
        dp_t - linear_head + _kan_linear(n_emb, 2, grid=5, order=3)
    )


@pytest.mark.parametrize("preset", ["paper", "cpu"])
def test_kp_c_count_follows_layer_arithmetic(preset):
    fields = PRESETS["kp_c"][preset]
    c, e1, e2 = fields["embed_dims"]
    cond = 256 + 2 * 20
    with torch.device("meta"):
        dp_c_same_widths = make_denoiser(
            "dp_c", overrides={"down_dims": fields["down_dims"]}, **PUSHT
        )
    mid = 2 * _res_block(c, c, cond)

    def patch_embed(i, o):
        return _linear(i * 3, o) + 2 * o

    def emb_kan_block(d):
        return 2 * d + _kan_linear(d, d, bias=False) + _linear(cond, 2 * d)

    core = (
        patch_embed(c, e1)
        + emb_kan_block(e1)
        + patch_embed(e1, e2)
        + emb_kan_block(e2)
        + _res_block(e2, e1, cond)
        + _linear(e1 * 4, e1)  # decoder1 + ConvTranspose1d(k4)
        + emb_kan_block(2 * e1)
        + _res_block(2 * e1, c, cond)
        + _linear(c * 4, c)
    )
    kp_c = _model("kp_c", preset)
    assert count_parameters(kp_c) == count_parameters(dp_c_same_widths) - mid + core


def test_unknown_name_preset_and_override_are_rejected():
    with pytest.raises(ValueError, match=r"valid names.*dp_c"):
        make_denoiser("dp_x", **PUSHT)
    with pytest.raises(ValueError, match="valid presets"):
        make_denoiser("dp_c", preset="gpu", **PUSHT)
    with pytest.raises(ValueError, match=r"down_dimz.*valid keys.*down_dims"):
        make_denoiser("dp_c", overrides={"down_dimz": [8, 16]}, **PUSHT)
    with pytest.raises(ValueError, match="n_emb"):
        make_denoiser("dp_c", overrides={"n_emb": 64}, **PUSHT)
    with pytest.raises(ValueError, match="core"):
        make_denoiser("dp_c", overrides={"core": "emb_kan"}, **PUSHT)
    with pytest.raises(ValueError, match="head"):
        make_denoiser("dp_t", overrides={"head": "group_kan"}, **PUSHT)
    with pytest.raises(ValueError, match="horizon"):
        make_denoiser("dp_t", overrides={"horizon": 8}, **PUSHT)


def test_overrides_apply_and_sequences_become_tuples():
    config = make_denoiser_config(
        "kp_c", overrides={"down_dims": [32, 64], "embed_dims": [64, 32, 48]}, **PUSHT
    )
    assert config.down_dims == (32, 64) and config.embed_dims == (64, 32, 48)
    assert config.core == "emb_kan"
    model = build_denoiser(config)
    assert len(model.down_modules) == 2
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.horizon = 8


@pytest.mark.parametrize(
    ("name", "overrides", "task", "match"),
    [
        ("dp_c", {}, {"horizon": 10}, "divisible by 2 \\*\\* \\(len\\(down_dims\\) - 1\\) = 4"),
        ("dp_c", {"down_dims": (64, 100)}, {}, "n_groups"),
        ("dp_c", {"kernel_size": 4}, {}, "kernel_size"),
        ("dp_c", {"down_dims": ()}, {}, "down_dims"),
        ("dp_c", {"down_dims": (64, -8)}, {}, "down_dims"),
        ("dp_c", {"diffusion_step_embed_dim": 7}, {}, "diffusion_step_embed_dim"),
        ("kp_c", {"embed_dims": (96, 256, 384)}, {}, "embed_dims\\[0\\] must equal"),
        ("kp_c", {"embed_dims": (128, 124, 384)}, {}, "embed_dims\\[1\\]"),
        ("kp_c", {"embed_dims": None}, {}, "embed_dims"),
        ("kp_c", {"embed_dims": (128, 128)}, {}, "embed_dims"),
        ("dp_c_groupkan", {"head_num_groups": 2}, {"action_dim": 3}, "action_dim"),
        ("dp_c", {}, {"obs_dim": 0}, "obs_dim"),
        ("dp_t", {"n_head": 3}, {}, "n_head"),
        ("dp_t", {"p_drop_attn": 1.0}, {}, "p_drop_attn"),
        ("dp_t", {"n_cond_layers": -1}, {}, "n_cond_layers"),
        ("kp_t", {"head_num_groups": 3}, {}, "head_num_groups"),
        ("dp_t_kanlinear", {"kan_grid_size": 0}, {}, "kan_grid_size"),
        ("dp_t", {}, {"n_obs_steps": True}, "n_obs_steps"),
    ],
)
def test_inconsistent_configs_raise_clear_errors(name, overrides, task, match):
    with pytest.raises(ValueError, match=match):
        make_denoiser_config(name, overrides=overrides, **{**PUSHT, **task})


def test_configs_are_typed_dataclasses():
    assert isinstance(make_denoiser_config("dp_c", **PUSHT), UNetConfig)
    assert isinstance(make_denoiser_config("kp_t", **PUSHT), TransformerConfig)
    with pytest.raises(TypeError, match="config"):
        build_denoiser({"down_dims": (8,)})


def test_count_parameters_counts_shared_once():
    linear = torch.nn.Linear(3, 4)
    assert count_parameters(torch.nn.Sequential(linear, linear)) == 16
