import math

import numpy as np
import pytest
import torch

from kan_policy.agents.noise_scheduler import DiffusionNoiseScheduler


def alpha_bar(time: np.ndarray) -> np.ndarray:
    return np.cos((time + 0.008) / 1.008 * np.pi / 2) ** 2


def oracle_output(scheduler, x0, prediction_type):
    """Denoiser that returns the exact target for a known clean sample x0."""

    def denoise(sample, t):
        abar = scheduler.alphas_cumprod[t].to(sample.dtype).view(-1, *([1] * (sample.ndim - 1)))
        eps = (sample - abar.sqrt() * x0) / (1 - abar).sqrt()
        if prediction_type == "epsilon":
            return eps
        if prediction_type == "sample":
            return x0
        return abar.sqrt() * eps - (1 - abar).sqrt() * x0

    return denoise


def randn64(shape, seed):
    return torch.randn(shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)


def gaussian_posterior(abar_t: float, abar_s: float, x0, xt):
    """q(x_s | x_t, x0) for s < t by Gaussian conditioning of the joint forward process."""
    ratio = abar_t / abar_s
    cov = math.sqrt(ratio) * (1 - abar_s)  # Cov(x_s, x_t | x0)
    var_t = 1 - abar_t
    mean = math.sqrt(abar_s) * x0 + cov / var_t * (xt - math.sqrt(abar_t) * x0)
    var = (1 - abar_s) - cov**2 / var_t
    return mean, var


def test_cosine_betas_match_independent_computation():
    n = 100
    scheduler = DiffusionNoiseScheduler(num_train_timesteps=n)
    grid = np.arange(n + 1) / n
    expected = np.minimum(1 - alpha_bar(grid[1:]) / alpha_bar(grid[:-1]), 0.999)
    np.testing.assert_allclose(scheduler.betas.numpy(), expected, rtol=1e-6, atol=1e-7)
    # Telescoping product: abar_i = abar((i + 1) / N) / abar(0) wherever the cap is inactive.
    uncapped = expected < 0.999
    telescoped = alpha_bar(grid[1:]) / alpha_bar(0.0)
    np.testing.assert_allclose(
        scheduler.alphas_cumprod.numpy()[uncapped], telescoped[uncapped], rtol=1e-4
    )
    assert torch.allclose(scheduler.alphas, 1 - scheduler.betas)


def test_cosine_schedule_reaches_pure_noise_unlike_torchrl_toy():
    assert DiffusionNoiseScheduler().alphas_cumprod[-1] < 1e-4
    toy = DiffusionNoiseScheduler(beta_schedule="linear", beta_start=1e-4, beta_end=0.02)
    assert toy.alphas_cumprod[-1] > 0.3


def test_buffers_move_with_to_and_are_not_persistent():
    scheduler = DiffusionNoiseScheduler().to(torch.float64)
    assert scheduler.alphas_cumprod.dtype == torch.float64
    assert scheduler.state_dict() == {}


def test_add_noise_formula_and_shape_checks():
    scheduler = DiffusionNoiseScheduler()
    x0 = torch.randn(3, 4, 2)
    noise = torch.randn(3, 4, 2)
    t = torch.tensor([0, 50, 99])
    out = scheduler.add_noise(x0, noise, t)
    for i in range(3):
        abar = scheduler.alphas_cumprod[t[i]]
        assert torch.allclose(out[i], abar.sqrt() * x0[i] + (1 - abar).sqrt() * noise[i])
    with pytest.raises(ValueError, match="noise shape"):
        scheduler.add_noise(x0, noise[:, :3], t)
    with pytest.raises(ValueError, match="shape"):
        scheduler.add_noise(x0, noise, torch.tensor([0, 1]))
    with pytest.raises(ValueError, match="lie in"):
        scheduler.add_noise(x0, noise, torch.tensor([0, 1, 100]))
    with pytest.raises(TypeError):
        scheduler.add_noise(x0, noise, torch.tensor([0.0, 1.0, 2.0]))


@pytest.mark.parametrize("sampler", ["ddpm", "ddim"])
@pytest.mark.parametrize("steps", [100, 16, 10])
@pytest.mark.parametrize("prediction_type", ["epsilon", "sample", "v_prediction"])
def test_samplers_recover_x0_from_exact_targets(sampler, steps, prediction_type):
    scheduler = DiffusionNoiseScheduler(prediction_type=prediction_type)
    x0 = torch.rand(5, 8, 2, generator=torch.Generator().manual_seed(1)) * 1.8 - 0.9
    out = scheduler.sample(
        oracle_output(scheduler, x0, prediction_type),
        x0.shape,
        num_inference_steps=steps,
        sampler=sampler,
        generator=torch.Generator().manual_seed(0),
    )
    assert torch.allclose(out, x0, atol=1e-5)


@pytest.mark.parametrize(("t", "t_prev"), [(99, 98), (50, 40), (10, 0), (0, -1)])
def test_ddpm_step_is_the_gaussian_posterior(t, t_prev):
    scheduler = DiffusionNoiseScheduler().double()
    abar = scheduler.alphas_cumprod
    x0 = torch.rand(64, 2, dtype=torch.float64) * 1.8 - 0.9
    xt = torch.randn(64, 2, dtype=torch.float64)
    abar_s = 1.0 if t_prev < 0 else float(abar[t_prev])
    mean, var = gaussian_posterior(float(abar[t]), abar_s, x0, xt)
    eps = (xt - abar[t].sqrt() * x0) / (1 - abar[t]).sqrt()
    outs = [
        scheduler.ddpm_step(eps, t, xt, torch.Generator().manual_seed(s), t_prev=t_prev)
        for s in (0, 1)
    ]
    noises = [randn64((64, 2), s) for s in (0, 1)]
    if t == 0:  # no noise at the last step
        assert torch.allclose(outs[0], outs[1])
        assert torch.allclose(outs[0], x0)
        return
    std = math.sqrt(var)
    assert torch.allclose(outs[0], mean + std * noises[0], atol=1e-10)
    assert torch.allclose(outs[1], mean + std * noises[1], atol=1e-10)


def test_ddim_eta_one_has_posterior_std_and_eta_zero_is_deterministic():
    scheduler = DiffusionNoiseScheduler().double()
    abar = scheduler.alphas_cumprod
    t, t_prev = 60, 50
    x0 = torch.rand(32, 3, dtype=torch.float64) - 0.5
    xt = torch.randn(32, 3, dtype=torch.float64)
    eps = (xt - abar[t].sqrt() * x0) / (1 - abar[t]).sqrt()
    det = [
        scheduler.ddim_step(eps, t, t_prev, xt, 0.0, torch.Generator().manual_seed(s))
        for s in (0, 1)
    ]
    assert torch.equal(det[0], det[1])
    assert torch.allclose(det[0], abar[t_prev].sqrt() * x0 + (1 - abar[t_prev]).sqrt() * eps)
    outs = [
        scheduler.ddim_step(eps, t, t_prev, xt, 1.0, torch.Generator().manual_seed(s))
        for s in (0, 1)
    ]
    noises = [randn64((32, 3), s) for s in (0, 1)]
    _, var = gaussian_posterior(float(abar[t]), float(abar[t_prev]), x0, xt)
    std_estimate = (outs[0] - outs[1]) / (noises[0] - noises[1])
    assert torch.allclose(std_estimate, torch.full_like(std_estimate, math.sqrt(var)), atol=1e-8)


def test_ddpm_timesteps_leading_spacing():
    scheduler = DiffusionNoiseScheduler()
    assert scheduler.ddpm_timesteps(10).tolist() == list(range(90, -1, -10))
    assert scheduler.ddim_timesteps(3).tolist() == [66, 33, 0]
    assert scheduler.ddpm_timesteps(100).tolist() == list(range(99, -1, -1))
    assert scheduler.ddim_timesteps(1).tolist() == [0]


@pytest.mark.parametrize("clip", [True, False])
def test_clip_sample_clamps_predicted_x0(clip):
    scheduler = DiffusionNoiseScheduler(clip_sample=clip, clip_sample_range=0.5)
    sample = torch.tensor([[2.0, -3.0, 0.2]])
    zero_eps = torch.zeros_like(sample)
    # From t=0 to "-1" DDIM returns the predicted x0 itself (abar_prev = 1).
    out = scheduler.ddim_step(zero_eps, 0, -1, sample)
    x0 = sample / scheduler.alphas_cumprod[0].sqrt()
    expected = x0.clamp(-0.5, 0.5) if clip else x0
    assert torch.allclose(out, expected)


def test_sampling_is_deterministic_under_seeded_generator():
    scheduler = DiffusionNoiseScheduler()

    def denoise(sample, t):
        return 0.3 * sample + t.view(-1, 1, 1) * 1e-3

    def run(seed, sampler):
        return scheduler.sample(
            denoise,
            (2, 4, 2),
            num_inference_steps=10,
            sampler=sampler,
            generator=torch.Generator().manual_seed(seed),
        )

    for sampler in ("ddpm", "ddim"):
        assert torch.equal(run(0, sampler), run(0, sampler))
        assert not torch.equal(run(0, sampler), run(1, sampler))


def test_sample_timesteps_range_shape_and_determinism():
    scheduler = DiffusionNoiseScheduler(num_train_timesteps=10)
    t = scheduler.sample_timesteps(5000, torch.Generator().manual_seed(0))
    assert t.shape == (5000,) and t.dtype == torch.long
    assert set(t.tolist()) == set(range(10))
    assert torch.equal(t, scheduler.sample_timesteps(5000, torch.Generator().manual_seed(0)))


def test_bad_arguments_raise_value_error():
    scheduler = DiffusionNoiseScheduler()
    with pytest.raises(ValueError, match="num_inference_steps"):
        scheduler.ddpm_timesteps(101)
    with pytest.raises(ValueError, match="num_inference_steps"):
        scheduler.sample(lambda x, t: x, (1, 2), num_inference_steps=0)
    with pytest.raises(ValueError, match="sampler"):
        scheduler.sample(lambda x, t: x, (1, 2), num_inference_steps=5, sampler="euler")
    with pytest.raises(ValueError, match="beta_schedule"):
        DiffusionNoiseScheduler(beta_schedule="cosine")
    with pytest.raises(ValueError, match="prediction_type"):
        DiffusionNoiseScheduler(prediction_type="noise")
    with pytest.raises(ValueError, match="t_prev"):
        scheduler.ddim_step(torch.zeros(1, 2), 10, 10, torch.zeros(1, 2))
    with pytest.raises(ValueError, match="model_output shape"):
        scheduler.ddpm_step(torch.zeros(1, 3), 10, torch.zeros(1, 2))
