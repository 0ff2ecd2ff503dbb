"""BET: k-means bins + offsets, the losses, temperature sampling and the chunk semantics."""

from __future__ import annotations

import pytest
import torch
from tiny_training import ACTION_DIM, OBS_DIM, synthetic_demonstrations

from kan_policy.agents.bet_bins import fit_kmeans
from kan_policy.agents.bet_config import BETPolicyConfig
from kan_policy.agents.bet_loss import focal_loss
from kan_policy.agents.bet_policy import BETPolicy
from kan_policy.agents.offline_training import make_optimizer
from kan_policy.agents.window_sampler import make_window_buffer

pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")


def tiny_bet(variant: str = "bet", **fields) -> BETPolicy:
    """A tiny BET policy (H 4, To 2, Ta 2, 8 bins) fitted on the synthetic demonstrations."""
    config = BETPolicyConfig(
        variant,
        OBS_DIM,
        ACTION_DIM,
        horizon=4,
        n_obs_steps=2,
        n_action_steps=2,
        num_bins=8,
        preset="tiny",
        **fields,
    )
    policy = BETPolicy(config)
    rows = synthetic_demonstrations()
    policy.fit_normalizer(rows["observation"], rows["action"])
    return policy


def test_kmeans_recovers_well_separated_clusters():
    centres = torch.tensor([[-0.8, -0.8], [0.8, -0.8], [0.0, 0.8]])
    generator = torch.Generator().manual_seed(0)
    points = centres.repeat_interleave(50, 0) + 0.02 * torch.randn(150, 2, generator=generator)
    fitted = fit_kmeans(points, 3, iters=20, generator=generator)
    assert torch.cdist(fitted, centres).min(dim=0).values.max() < 0.02


def test_bin_centre_plus_offset_reconstructs_the_training_actions():
    policy = tiny_bet()
    rows = synthetic_demonstrations()
    naction = policy.normalizer.normalize("action", rows["action"])
    bins, offsets = policy.bins.encode(naction)
    assert bins.shape == (rows.shape[0],) and int(bins.max()) < 8
    reconstructed = policy.normalizer.unnormalize("action", policy.bins.decode(bins, offsets))
    assert torch.allclose(reconstructed, rows["action"], atol=1e-5)
    # the bins are k-means ones: each action's offset is to its nearest centre, and small
    nearest = torch.cdist(naction, policy.bins.centres).min(dim=1).values
    assert torch.allclose(offsets.norm(dim=-1), nearest, atol=1e-5)
    assert nearest.max() < 0.5 * torch.cdist(naction, naction).max()


def test_more_bins_than_distinct_actions_is_a_clear_error():
    rows = synthetic_demonstrations(n_episodes=1, length=10)
    policy = BETPolicy(BETPolicyConfig("bet", OBS_DIM, ACTION_DIM, preset="tiny"))
    with pytest.raises(ValueError, match=r"bet\.num_bins=24 exceeds the 10 distinct actions"):
        policy.fit_normalizer(rows["observation"], rows["action"])


def test_focal_loss_is_cross_entropy_at_gamma_0_and_down_weights_easy_samples():
    logits = torch.tensor([[4.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    target = torch.tensor([0, 0])
    ce = torch.nn.functional.cross_entropy(logits, target, reduction="none")
    assert torch.allclose(focal_loss(logits, target, 0.0), ce)
    ratio = focal_loss(logits, target, 2.0) / ce
    assert ratio[0] < 0.01 and ratio[1] == pytest.approx((2 / 3) ** 2)


def test_training_lowers_both_losses_and_the_greedy_chunk_follows_the_demonstration():
    torch.manual_seed(0)
    policy = tiny_bet()
    rows = synthetic_demonstrations()
    buffer = make_window_buffer(
        rows, horizon=4, n_obs_steps=2, n_action_steps=2, batch_size=32,
        generator=torch.Generator().manual_seed(0),
    )  # fmt: skip
    loss = policy.make_loss(generator=None, mask_padding=True)
    optimizer = make_optimizer(policy, lr=3e-3, betas=(0.9, 0.95), weight_decay=0.1)
    batch = buffer.sample()
    before = loss(batch)
    for _ in range(60):
        out = loss(buffer.sample())
        optimizer.zero_grad()
        (out["loss_bins"] + out["loss_offsets"]).backward()
        optimizer.step()
    after = loss(batch)
    assert after["loss_bins"] < 0.5 * before["loss_bins"]
    assert after["loss_offsets"] < 0.5 * before["loss_offsets"]
    policy.eval().with_sampling_overrides(temperature=1e-4)  # ~argmax bin
    obs = rows["observation"][10:12]
    _, chunk = policy(obs)
    span = rows["action"].max(0).values - rows["action"].min(0).values
    assert ((chunk - rows["action"][11:13]).abs() < 0.25 * span).all()


def test_the_chunk_slices_the_prediction_and_seeded_sampling_repeats():
    policy = tiny_bet().eval()
    obs = synthetic_demonstrations()["observation"][:2].expand(3, 2, OBS_DIM)
    policy.set_sampling_seed(3)
    pred, chunk = policy(obs)
    assert pred.shape == (3, 4, ACTION_DIM) and torch.equal(chunk, pred[:, 1:3])
    policy.set_sampling_seed(3)
    assert torch.equal(policy(obs)[0], pred)
    with pytest.raises(ValueError, match="temperature must be > 0"):
        policy.with_sampling_overrides(temperature=0.0)
    with pytest.raises(ValueError, match="no sampling setting"):
        policy.with_sampling_overrides(sampler="ddim")


def test_an_unfitted_policy_refuses_to_act():
    policy = BETPolicy(BETPolicyConfig("bet", OBS_DIM, ACTION_DIM, preset="tiny"))
    with pytest.raises(RuntimeError, match="not fitted"):
        policy(torch.zeros(1, 3, OBS_DIM))
