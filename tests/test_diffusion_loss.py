import pytest
import torch
from tensordict import TensorDict
from torch import nn

from kan_policy.agents.diffusion_loss import DiffusionChunkLoss
from kan_policy.agents.noise_scheduler import DiffusionNoiseScheduler
from kan_policy.agents.normalizer import LinearNormalizer

B, H, A, DO, TO = 6, 8, 2, 3, 2


class StubPolicy(nn.Module):
    """Linear denoiser that records what the loss feeds it."""

    def __init__(self, prediction_type="epsilon", normalizer=None):
        super().__init__()
        self.net = nn.Linear(A + TO * DO, A)
        self.scheduler = DiffusionNoiseScheduler(prediction_type=prediction_type)
        self.normalizer = normalizer
        self.calls = []

    def denoiser(self, sample, t, obs):
        self.calls.append((sample.detach().clone(), t.clone(), obs.detach().clone()))
        cond = obs.flatten(1)[:, None].expand(-1, sample.shape[1], -1)
        return self.net(torch.cat([sample, cond], dim=-1))


def make_batch(seed=0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            "action": torch.rand(B, H, A, generator=g) * 2 - 1,
            "observation": torch.randn(B, H, DO, generator=g),
            "is_pad": torch.rand(B, H, generator=g) < 0.3,
        },
        batch_size=[B, H],
    )


def recovered_noise(policy, x0):
    """The noise the loss used, recovered from the noisy sample the denoiser received."""
    sample, t, _ = policy.calls[-1]
    abar = policy.scheduler.alphas_cumprod[t].view(-1, 1, 1)
    return (sample - abar.sqrt() * x0) / (1 - abar).sqrt(), t


def test_loss_is_mse_between_prediction_and_noise():
    policy = StubPolicy()
    loss_fn = DiffusionChunkLoss(policy, n_obs_steps=TO, mask_padding=False)
    batch = make_batch()
    loss = loss_fn(batch)["loss_diffusion"]
    noise, t = recovered_noise(policy, batch["action"])
    sample, _, obs = policy.calls[-1]
    with torch.no_grad():
        pred = policy.net(torch.cat([sample, obs.flatten(1)[:, None].expand(-1, H, -1)], -1))
    assert torch.allclose(loss, ((pred - noise) ** 2).mean(), atol=1e-5)
    assert t.shape == (B,) and t.dtype == torch.long
    assert torch.equal(obs, batch["observation"][:, :TO])
    assert abs(noise.std().item() - 1) < 0.35  # the recovered noise is standard normal


def test_padding_mask_excludes_padded_steps():
    policy = StubPolicy()
    batch = make_batch()
    masked = DiffusionChunkLoss(policy, n_obs_steps=TO, generator=torch.Generator().manual_seed(3))
    loss = masked(batch)["loss_diffusion"]
    noise, _ = recovered_noise(policy, batch["action"])
    sample, _, obs = policy.calls[-1]
    with torch.no_grad():
        pred = policy.net(torch.cat([sample, obs.flatten(1)[:, None].expand(-1, H, -1)], -1))
    valid = ~batch["is_pad"]
    expected = ((pred - noise) ** 2)[valid].mean()
    assert torch.allclose(loss, expected, atol=1e-5)
    # changing actions at padded steps only does not change the loss (same noise and t)
    altered = batch.clone()
    altered["action"][batch["is_pad"]] = 0.9
    again = DiffusionChunkLoss(policy, n_obs_steps=TO, generator=torch.Generator().manual_seed(3))
    unmasked = DiffusionChunkLoss(
        policy, n_obs_steps=TO, generator=torch.Generator().manual_seed(3), mask_padding=False
    )
    assert torch.allclose(again(altered)["loss_diffusion"], loss, atol=1e-6)
    assert not torch.allclose(unmasked(altered)["loss_diffusion"], loss, atol=1e-4)


def test_normalizer_is_applied_to_actions_and_observations():
    data = make_batch(1)
    normalizer = LinearNormalizer().fit(
        {
            "action": data["action"].flatten(0, 1) * 5 + 2,
            "observation": data["observation"].flatten(0, 1) * 3,
        }
    )
    policy = StubPolicy(normalizer=normalizer)
    raw = make_batch(2)
    raw["action"] = raw["action"] * 5 + 2
    DiffusionChunkLoss(policy, n_obs_steps=TO)(raw)
    _, _, obs = policy.calls[-1]
    obs_raw = raw["observation"][:, :TO]
    lo = normalizer.input_stats("observation")["min"]
    hi = normalizer.input_stats("observation")["max"]
    assert torch.allclose(obs, 2 * (obs_raw - lo) / (hi - lo) - 1, atol=1e-5)
    a_lo = normalizer.input_stats("action")["min"]
    a_hi = normalizer.input_stats("action")["max"]
    noise, _ = recovered_noise(policy, 2 * (raw["action"] - a_lo) / (a_hi - a_lo) - 1)
    assert abs(noise.std().item() - 1) < 0.35 and abs(noise.mean().item()) < 0.3


def test_sample_prediction_regresses_x0():
    policy = StubPolicy(prediction_type="sample")
    batch = make_batch()
    loss = DiffusionChunkLoss(policy, n_obs_steps=TO, mask_padding=False)(batch)["loss_diffusion"]
    sample, _, obs = policy.calls[-1]
    with torch.no_grad():
        pred = policy.net(torch.cat([sample, obs.flatten(1)[:, None].expand(-1, H, -1)], -1))
    assert torch.allclose(loss, ((pred - batch["action"]) ** 2).mean(), atol=1e-5)


def test_gradients_flow_and_generator_makes_it_deterministic():
    policy = StubPolicy()
    batch = make_batch()

    def run():
        return DiffusionChunkLoss(
            policy, n_obs_steps=TO, generator=torch.Generator().manual_seed(7)
        )(batch)

    out = run()
    out["loss_diffusion"].backward()
    assert policy.net.weight.grad is not None and policy.net.weight.grad.abs().sum() > 0
    assert torch.equal(run()["loss_diffusion"], out["loss_diffusion"].detach())
    assert set(DiffusionChunkLoss(policy, n_obs_steps=TO).parameters()) == set(policy.parameters())


def test_set_keys_reads_other_entries():
    policy = StubPolicy()
    loss_fn = DiffusionChunkLoss(policy, n_obs_steps=TO)
    loss_fn.set_keys(action="act", observation=("obs", "state"), is_pad="pad")
    batch = make_batch()
    renamed = TensorDict(
        {"act": batch["action"], "obs": {"state": batch["observation"]}, "pad": batch["is_pad"]},
        batch_size=[B, H],
    )
    assert torch.isfinite(loss_fn(renamed)["loss_diffusion"])
    assert loss_fn.in_keys == ["act", ("obs", "state"), "pad"]


def test_wrong_shapes_and_arguments_raise():
    policy = StubPolicy()
    loss_fn = DiffusionChunkLoss(policy, n_obs_steps=TO)
    batch = make_batch()
    with pytest.raises(ValueError, match="action"):
        loss_fn(
            TensorDict({"action": batch["action"][:, 0], "observation": batch["observation"]}, [B])
        )
    short = TensorDict({"action": batch["action"], "observation": batch["observation"][:, :1]}, [B])
    with pytest.raises(ValueError, match="n_obs_steps"):
        loss_fn(short)
    bad_pad = batch.clone()
    bad_pad["is_pad"] = bad_pad["is_pad"].float()
    with pytest.raises(ValueError, match="is_pad"):
        loss_fn(bad_pad)
    policy.denoiser = lambda sample, t, obs: sample[:, :-1]
    with pytest.raises(ValueError, match="denoiser output shape"):
        loss_fn(batch)
    with pytest.raises(TypeError, match="denoiser"):
        DiffusionChunkLoss(nn.Linear(2, 2), n_obs_steps=TO)
    with pytest.raises(ValueError, match="n_obs_steps"):
        DiffusionChunkLoss(StubPolicy(), n_obs_steps=0)
    with pytest.raises(ValueError, match="reduction"):
        DiffusionChunkLoss(StubPolicy(), n_obs_steps=TO, reduction="none")
