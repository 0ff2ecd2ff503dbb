import pytest
import torch
from tiny_training import denoiser_inputs as _inputs
from torch import nn

from kan_policy.modules.denoiser_factory import count_parameters, make_denoiser
from kan_policy.modules.group_kan import GroupKAN
from kan_policy.modules.group_rational import GroupRational
from kan_policy.modules.kan_linear import KANLinear
from kan_policy.modules.transformer_denoiser import TransformerDenoiser

TINY = {"n_layer": 2, "n_head": 2, "n_emb": 16}
TRANSFORMERS = ["dp_t", "kp_t", "dp_t_kanlinear"]


# Eager KAN kernels (no compile wait) and one thread: see tests/conftest.py.
pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")


def _tiny(name, horizon=6, action_dim=2, n_obs_steps=2, obs_dim=3, **overrides):
    torch.manual_seed(0)
    model = make_denoiser(
        name,
        action_dim=action_dim,
        obs_dim=obs_dim,
        n_obs_steps=n_obs_steps,
        horizon=horizon,
        overrides={**TINY, **overrides},
    )
    return model.eval()


def test_dp_t_parameter_count_matches_diffusion_policy():
    # TransformerForDiffusion, Push-T low-dim: T16, To2, cond 20, emb 256, 8 layers, 4 heads.
    with torch.device("meta"):
        model = TransformerDenoiser(2, 20, 2, 16, n_layer=8, n_head=4, n_emb=256)
    assert count_parameters(model) == 8_965_122


def test_dp_t_optim_groups_match_diffusion_policy_split():
    with torch.device("meta"):
        model = TransformerDenoiser(2, 20, 2, 16, n_layer=8, n_head=4, n_emb=256)
    decay, no_decay = model.optim_groups(0.1)
    assert decay["weight_decay"] == 0.1 and no_decay["weight_decay"] == 0.0
    # Diffusion Policy: 53 decayed tensors (8,919,040 params), 106 others (46,082 params) of which
    # one is its empty `_dummy_variable`, which this module does not have.
    assert len(decay["params"]) == 53
    assert sum(p.numel() for p in decay["params"]) == 8_919_040
    assert len(no_decay["params"]) == 105
    assert sum(p.numel() for p in no_decay["params"]) == 46_082


@pytest.mark.parametrize("name", TRANSFORMERS)
def test_optim_groups_partition_all_parameters(name):
    model = _tiny(name)
    groups = model.optim_groups(1e-3)
    ids = [id(p) for g in groups for p in g["params"]]
    assert len(ids) == len(set(ids))
    assert set(ids) == {id(p) for p in model.parameters()}


@pytest.mark.parametrize(
    ("horizon", "action_dim", "n_obs_steps", "obs_dim"), [(16, 2, 2, 20), (5, 7, 3, 4)]
)
@pytest.mark.parametrize("name", TRANSFORMERS)
def test_transformer_variants_forward_shape_and_grads(
    name, horizon, action_dim, n_obs_steps, obs_dim
):
    model = _tiny(name, horizon, action_dim, n_obs_steps, obs_dim).train()
    sample, timestep, obs = _inputs(3, horizon, action_dim, n_obs_steps, obs_dim)
    out = model(sample, timestep, obs)
    assert out.shape == (3, horizon, action_dim)
    assert out.dtype == torch.float32
    out.square().mean().backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None]
    assert not missing, f"parameters without gradient: {missing}"
    zero = [n for n, p in model.named_parameters() if not p.grad.abs().sum() > 0]
    assert not zero, f"parameters with an all-zero gradient: {zero}"


@pytest.mark.parametrize("name", TRANSFORMERS)
def test_causal_attention_ignores_later_actions(name):
    model = _tiny(name, horizon=8)
    sample, timestep, obs = _inputs(2, 8, 2, 2, 3)
    with torch.no_grad():
        out = model(sample, timestep, obs)
        perturbed = sample.clone()
        perturbed[:, 5:] += 3.0
        out_perturbed = model(sample=perturbed, timestep=timestep, obs=obs)
    torch.testing.assert_close(out_perturbed[:, :5], out[:, :5], rtol=1e-5, atol=1e-6)
    assert not torch.allclose(out_perturbed[:, 5:], out[:, 5:])


def test_memory_mask_hides_later_observations_from_first_action():
    # Diffusion Policy's memory mask for To=2: action token 0 sees the step token and obs token 0
    # only; action tokens >= 1 also see obs token 1.
    model = _tiny("dp_t", horizon=4)
    sample, timestep, obs = _inputs(2, 4, 2, 2, 3)
    with torch.no_grad():
        out = model(sample, timestep, obs)
        perturbed = obs.clone()
        perturbed[:, 1] += 3.0
        out_perturbed = model(sample, timestep, perturbed)
    torch.testing.assert_close(out_perturbed[:, 0], out[:, 0], rtol=1e-5, atol=1e-6)
    assert not torch.allclose(out_perturbed[:, 1:], out[:, 1:])


def test_non_causal_attention_sees_later_actions():
    model = _tiny("dp_t", horizon=8, causal_attn=False)
    sample, timestep, obs = _inputs(2, 8, 2, 2, 3)
    with torch.no_grad():
        out = model(sample, timestep, obs)
        perturbed = sample.clone()
        perturbed[:, 5:] += 3.0
        assert not torch.allclose(model(perturbed, timestep, obs)[:, :5], out[:, :5])


def test_transformer_uses_timestep():
    model = _tiny("dp_t")
    sample, timestep, obs = _inputs(2, 6, 2, 2, 3)
    with torch.no_grad():
        assert not torch.allclose(model(sample, timestep, obs), model(sample, timestep + 5, obs))
        torch.testing.assert_close(model(sample, 4, obs), model(sample, torch.full((2,), 4), obs))


def test_transformer_init_follows_diffusion_policy():
    torch.manual_seed(0)
    model = TransformerDenoiser(2, 20, 2, 16, n_layer=2, n_head=4, n_emb=256)
    for module in model.modules():
        if isinstance(module, nn.Linear):
            assert module.weight.std().item() == pytest.approx(0.02, rel=0.1)
            assert torch.all(module.bias == 0)
        if isinstance(module, nn.LayerNorm):
            assert torch.all(module.weight == 1) and torch.all(module.bias == 0)
    assert model.pos_emb.std().item() == pytest.approx(0.02, rel=0.1)
    assert model.decoder.layers[0].self_attn.in_proj_weight.std().item() == pytest.approx(
        0.02, rel=0.1
    )


def test_transformer_rejects_bad_inputs():
    model = _tiny("dp_t", horizon=6)
    sample, timestep, obs = _inputs(2, 6, 2, 2, 3)
    with pytest.raises(ValueError, match="horizon"):
        model(sample[:, :5], timestep, obs)
    with pytest.raises(ValueError, match="obs"):
        model(sample, timestep, obs[..., :2])
    with pytest.raises(ValueError, match="n_head"):
        TransformerDenoiser(2, 3, 2, 6, n_head=3, n_emb=16)


def test_kp_t_head_is_group_kan_with_rationals_trained_without_decay():
    model = _tiny("kp_t").train()
    assert isinstance(model.head, GroupKAN)
    rational_params = [
        p for m in model.head.modules() if isinstance(m, GroupRational) for p in m.parameters()
    ]
    assert len(rational_params) >= 4  # numerator and denominator of K1 and K2
    decay, no_decay = model.optim_groups(0.1)
    no_decay_ids = {id(p) for p in no_decay["params"]}
    assert all(id(p) in no_decay_ids for p in rational_params)
    assert id(model.head.fc1.weight) in {id(p) for p in decay["params"]}

    before = [p.detach().clone() for p in rational_params]
    optimizer = torch.optim.AdamW(model.optim_groups(0.1), lr=1e-3)
    sample, timestep, obs = _inputs(4, 6, 2, 2, 3)
    model(sample, timestep, obs).square().mean().backward()
    optimizer.step()
    for old, new in zip(before, rational_params):
        assert not torch.equal(old, new.detach())


def test_dp_t_kanlinear_head_is_kan_linear_with_decayed_weights():
    model = _tiny("dp_t_kanlinear")
    assert isinstance(model.head, KANLinear)
    decay_ids = {id(p) for p in model.optim_groups(0.1)[0]["params"]}
    assert id(model.head.base_weight) in decay_ids
    assert id(model.head.spline_weight) in decay_ids
    assert id(model.head.spline_scaler) not in decay_ids
