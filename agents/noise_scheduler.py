"""Diffusion noise schedule with DDPM and DDIM samplers, as Diffusion Policy configures diffusers.

Diffusion Policy drives its denoisers with diffusers' ``DDPMScheduler`` (100 training steps,
``squaredcos_cap_v2``, ``fixed_small`` variance, ``clip_sample=True``, epsilon prediction) and
optionally ``DDIMScheduler`` (``set_alpha_to_one=True``, ``steps_offset=0``). This module
reimplements that arithmetic as one ``nn.Module`` whose schedule tensors are buffers, so it moves
with ``.to()`` together with the policy that owns it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

BETA_SCHEDULES = ("squaredcos_cap_v2", "linear")
PREDICTION_TYPES = ("epsilon", "sample", "v_prediction")
SAMPLERS = ("ddim", "ddpm")

DenoiseFn = Callable[[Tensor, Tensor], Tensor]


def cosine_betas(num_train_timesteps: int, max_beta: float = 0.999) -> Tensor:
    """Nichol & Dhariwal cosine schedule (diffusers' ``betas_for_alpha_bar``).

    ``beta_i = min(1 - abar((i + 1) / N) / abar(i / N), max_beta)`` with
    ``abar(t) = cos((t + 0.008) / 1.008 * pi / 2) ** 2``.

    Args:
        num_train_timesteps: Number of diffusion steps ``N``.
        max_beta: Upper cap of every beta (avoids the singular last step).

    Returns:
        Float32 tensor of shape ``(N,)``.
    """

    def alpha_bar(time: float) -> float:
        return math.cos((time + 0.008) / 1.008 * math.pi / 2) ** 2

    betas = [
        min(
            1 - alpha_bar((i + 1) / num_train_timesteps) / alpha_bar(i / num_train_timesteps),
            max_beta,
        )
        for i in range(num_train_timesteps)
    ]
    return torch.tensor(betas, dtype=torch.float32)


def _as_int_timestep(t: int | Tensor, name: str) -> int:
    if isinstance(t, Tensor):
        if t.numel() != 1 or t.is_floating_point() or t.is_complex():
            raise ValueError(f"{name} must be an int or a one-element integer tensor, got {t!r}")
        return int(t.item())
    if isinstance(t, bool) or not isinstance(t, int):
        raise TypeError(f"{name} must be an int, got {type(t).__name__}")
    return t


class DiffusionNoiseScheduler(nn.Module):
    """Forward noising, training targets and DDPM/DDIM reverse steps of a discrete diffusion.

    The buffers ``betas``, ``alphas`` and ``alphas_cumprod`` (shape ``(N,)``) are not persistent:
    they are derived from the constructor arguments, so checkpoints neither store nor require them.

    Args:
        num_train_timesteps: Number of training diffusion steps ``N``.
        beta_schedule: ``"squaredcos_cap_v2"`` (cosine, max beta 0.999) or ``"linear"``.
        clip_sample: Whether reverse steps clamp the predicted ``x0``.
        clip_sample_range: Clamp bound for the predicted ``x0`` (normalized action units).
        prediction_type: What the denoiser predicts: ``"epsilon"`` (noise), ``"sample"`` (x0) or
            ``"v_prediction"``.
        beta_start: First beta of the ``"linear"`` schedule (ignored by the cosine schedule).
        beta_end: Last beta of the ``"linear"`` schedule (ignored by the cosine schedule).

    Raises:
        ValueError: On an unknown schedule or prediction type, or non-positive sizes.
    """

    betas: Tensor
    alphas: Tensor
    alphas_cumprod: Tensor

    def __init__(
        self,
        num_train_timesteps: int = 100,
        beta_schedule: str = "squaredcos_cap_v2",
        clip_sample: bool = True,
        clip_sample_range: float = 1.0,
        prediction_type: str = "epsilon",
        beta_start: float = 1e-4,
        beta_end: float = 2e-2,
    ) -> None:
        super().__init__()
        if isinstance(num_train_timesteps, bool) or not isinstance(num_train_timesteps, int):
            raise TypeError(
                f"num_train_timesteps must be an int, got {type(num_train_timesteps).__name__}"
            )
        if num_train_timesteps < 1:
            raise ValueError(f"num_train_timesteps must be >= 1, got {num_train_timesteps}")
        if beta_schedule not in BETA_SCHEDULES:
            raise ValueError(
                f"beta_schedule must be one of {BETA_SCHEDULES}, got {beta_schedule!r}"
            )
        if prediction_type not in PREDICTION_TYPES:
            raise ValueError(
                f"prediction_type must be one of {PREDICTION_TYPES}, got {prediction_type!r}"
            )
        if not clip_sample_range > 0:
            raise ValueError(f"clip_sample_range must be > 0, got {clip_sample_range}")
        if beta_schedule == "linear" and not 0 < beta_start <= beta_end < 1:
            raise ValueError(
                "linear schedule needs 0 < beta_start <= beta_end < 1, got "
                f"beta_start={beta_start}, beta_end={beta_end}"
            )
        self.num_train_timesteps = num_train_timesteps
        self.beta_schedule = beta_schedule
        self.clip_sample = bool(clip_sample)
        self.clip_sample_range = float(clip_sample_range)
        self.prediction_type = prediction_type
        if beta_schedule == "squaredcos_cap_v2":
            betas = cosine_betas(num_train_timesteps)
        else:
            betas = torch.linspace(beta_start, beta_end, num_train_timesteps, dtype=torch.float32)
        alphas = 1.0 - betas
        self.register_buffer("betas", betas, persistent=False)
        self.register_buffer("alphas", alphas, persistent=False)
        self.register_buffer("alphas_cumprod", torch.cumprod(alphas, dim=0), persistent=False)

    def extra_repr(self) -> str:
        """Constructor settings, for ``repr``."""
        return (
            f"num_train_timesteps={self.num_train_timesteps}, "
            f"beta_schedule={self.beta_schedule!r}, "
            f"clip_sample={self.clip_sample}, clip_sample_range={self.clip_sample_range}, "
            f"prediction_type={self.prediction_type!r}"
        )

    # ----------------------------------------------------------------------------- training side

    def _check_batch_timesteps(self, x0: Tensor, t: Tensor) -> None:
        if not isinstance(t, Tensor) or t.dtype != torch.long:
            raise TypeError(f"t must be an int64 tensor of shape (B,), got {t!r}")
        if t.ndim != 1 or x0.ndim < 1 or t.shape[0] != x0.shape[0]:
            batch = x0.shape[0] if x0.ndim else "?"
            raise ValueError(f"t must have shape (B,) = ({batch},), got {tuple(t.shape)}")
        if t.numel() and (int(t.min()) < 0 or int(t.max()) >= self.num_train_timesteps):
            raise ValueError(f"t must lie in [0, {self.num_train_timesteps - 1}]")

    def _batch_coefficients(self, x0: Tensor, t: Tensor) -> tuple[Tensor, Tensor]:
        """``sqrt(abar_t)`` and ``sqrt(1 - abar_t)`` shaped ``(B, 1, ..., 1)`` like ``x0``."""
        abar = self.alphas_cumprod.to(x0.device)[t.to(x0.device)]
        view = (-1,) + (1,) * (x0.ndim - 1)
        return abar.sqrt().to(x0.dtype).view(view), (1 - abar).sqrt().to(x0.dtype).view(view)

    def add_noise(self, x0: Tensor, noise: Tensor, t: Tensor) -> Tensor:
        """Forward process ``x_t = sqrt(abar_t) * x0 + sqrt(1 - abar_t) * noise``.

        Args:
            x0: Clean samples, shape ``(B, ...)``.
            noise: Standard normal noise, same shape as ``x0``.
            t: Training timesteps, int64 of shape ``(B,)`` in ``[0, N)``.

        Returns:
            Noisy samples, same shape and dtype as ``x0``.
        """
        if noise.shape != x0.shape:
            raise ValueError(f"noise shape {tuple(noise.shape)} != x0 shape {tuple(x0.shape)}")
        self._check_batch_timesteps(x0, t)
        signal, sigma = self._batch_coefficients(x0, t)
        return signal * x0 + sigma * noise

    def training_target(self, x0: Tensor, noise: Tensor, t: Tensor) -> Tensor:
        """What the denoiser must output for ``add_noise(x0, noise, t)`` under ``prediction_type``.

        Args:
            x0: Clean samples, shape ``(B, ...)``.
            noise: The noise given to ``add_noise``, same shape as ``x0``.
            t: Training timesteps, int64 of shape ``(B,)``.

        Returns:
            ``noise`` (epsilon), ``x0`` (sample) or ``sqrt(abar) * noise - sqrt(1 - abar) * x0``
            (v_prediction), same shape as ``x0``.
        """
        if noise.shape != x0.shape:
            raise ValueError(f"noise shape {tuple(noise.shape)} != x0 shape {tuple(x0.shape)}")
        self._check_batch_timesteps(x0, t)
        if self.prediction_type == "epsilon":
            return noise
        if self.prediction_type == "sample":
            return x0
        signal, sigma = self._batch_coefficients(x0, t)
        return signal * noise - sigma * x0

    def sample_timesteps(
        self,
        batch: int,
        generator: torch.Generator | None = None,
        device: torch.device | str | None = None,
    ) -> Tensor:
        """Uniform training timesteps.

        Args:
            batch: Number of timesteps ``B``.
            generator: Random generator (global RNG when ``None``); draws happen on its device.
            device: Output device (defaults to the buffers' device).

        Returns:
            Int64 tensor of shape ``(B,)`` with values in ``[0, N)``.
        """
        if isinstance(batch, bool) or not isinstance(batch, int) or batch < 0:
            raise ValueError(f"batch must be a non-negative int, got {batch!r}")
        device = self.alphas_cumprod.device if device is None else torch.device(device)
        draw_device = device if generator is None else generator.device
        t = torch.randint(
            0, self.num_train_timesteps, (batch,), generator=generator, device=draw_device
        )
        return t.to(device)

    def sample_noise(
        self,
        shape: Sequence[int],
        *,
        generator: torch.Generator | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> Tensor:
        """Standard normal noise drawn on the generator's device, then moved (as diffusers does).

        Args:
            shape: Output shape.
            generator: Random generator (global RNG when ``None``).
            device: Output device (defaults to the buffers' device).
            dtype: Output dtype (defaults to ``torch.get_default_dtype()``).

        Returns:
            Tensor of ``shape`` with N(0, 1) entries.
        """
        device = self.alphas_cumprod.device if device is None else torch.device(device)
        dtype = torch.get_default_dtype() if dtype is None else dtype
        draw_device = device if generator is None else generator.device
        noise = torch.randn(tuple(shape), generator=generator, device=draw_device, dtype=dtype)
        return noise.to(device)

    # ------------------------------------------------------------------------------ sampling side

    def _leading_timesteps(self, num_inference_steps: int) -> Tensor:
        if isinstance(num_inference_steps, bool) or not isinstance(num_inference_steps, int):
            raise TypeError(
                f"num_inference_steps must be an int, got {type(num_inference_steps).__name__}"
            )
        if not 1 <= num_inference_steps <= self.num_train_timesteps:
            raise ValueError(
                f"num_inference_steps must be in [1, num_train_timesteps="
                f"{self.num_train_timesteps}], got {num_inference_steps}"
            )
        step_ratio = self.num_train_timesteps // num_inference_steps
        return torch.arange(num_inference_steps - 1, -1, -1, dtype=torch.long) * step_ratio

    def ddpm_timesteps(self, num_inference_steps: int) -> Tensor:
        """DDPM inference timesteps, diffusers' ``"leading"`` spacing.

        Args:
            num_inference_steps: Number of reverse steps ``n`` in ``[1, N]``.

        Returns:
            Int64 CPU tensor ``(n,)``, descending: ``[(n-1)*r, ..., r, 0]`` with ``r = N // n``.
        """
        return self._leading_timesteps(num_inference_steps)

    def ddim_timesteps(self, num_inference_steps: int) -> Tensor:
        """DDIM inference timesteps (same ``"leading"`` spacing as DDPM with ``steps_offset=0``).

        Args:
            num_inference_steps: Number of reverse steps ``n`` in ``[1, N]``.

        Returns:
            Int64 CPU tensor ``(n,)``, descending, ending at 0.
        """
        return self._leading_timesteps(num_inference_steps)

    def _step_alphas(self, t: int | Tensor, t_prev: int | Tensor | None) -> tuple[Tensor, Tensor]:
        """``abar_t`` and ``abar_prev`` (1 when ``t_prev < 0``) as 0-d buffer-dtype tensors."""
        t = _as_int_timestep(t, "t")
        t_prev = t - 1 if t_prev is None else _as_int_timestep(t_prev, "t_prev")
        if not 0 <= t < self.num_train_timesteps:
            raise ValueError(f"t must lie in [0, {self.num_train_timesteps - 1}], got {t}")
        if not -1 <= t_prev < t:
            raise ValueError(f"t_prev must lie in [-1, t - 1] = [-1, {t - 1}], got {t_prev}")
        abar = self.alphas_cumprod[t]
        abar_prev = self.alphas_cumprod[t_prev] if t_prev >= 0 else torch.ones_like(abar)
        return abar, abar_prev

    def _predict_x0_and_eps(
        self, model_output: Tensor, sample: Tensor, abar: Tensor
    ) -> tuple[Tensor, Tensor]:
        """Predicted clean sample (clipped when configured) and the unclipped-model epsilon."""
        if model_output.shape != sample.shape:
            raise ValueError(
                f"model_output shape {tuple(model_output.shape)} != sample shape "
                f"{tuple(sample.shape)}"
            )
        signal = abar.sqrt().to(device=sample.device, dtype=sample.dtype)
        sigma = (1 - abar).sqrt().to(device=sample.device, dtype=sample.dtype)
        if self.prediction_type == "epsilon":
            x0 = (sample - sigma * model_output) / signal
            eps = model_output
        elif self.prediction_type == "sample":
            x0 = model_output
            eps = (sample - signal * x0) / sigma
        else:
            x0 = signal * sample - sigma * model_output
            eps = signal * model_output + sigma * sample
        if self.clip_sample:
            x0 = x0.clamp(-self.clip_sample_range, self.clip_sample_range)
        return x0, eps

    def ddpm_step(
        self,
        model_output: Tensor,
        t: int | Tensor,
        sample: Tensor,
        generator: torch.Generator | None = None,
        *,
        t_prev: int | Tensor | None = None,
    ) -> Tensor:
        """One DDPM posterior step ``x_t -> x_{t_prev}`` with ``fixed_small`` variance.

        With fewer inference than training steps, diffusers' DDPMScheduler jumps from ``t`` to
        ``t_prev = t - N // n`` and uses ``beta = 1 - abar_t / abar_prev`` for that jump; pass that
        ``t_prev`` (as ``sample`` does). Noise is added only when ``t > 0``.

        Args:
            model_output: Denoiser output at ``t``, same shape as ``sample``.
            t: Current timestep in ``[0, N)``.
            sample: Current noisy sample ``x_t``.
            generator: Random generator for the posterior noise (global RNG when ``None``).
            t_prev: Timestep reached by the step, in ``[-1, t)``; defaults to ``t - 1``.

        Returns:
            ``x_{t_prev}``, same shape and dtype as ``sample``.
        """
        abar, abar_prev = self._step_alphas(t, t_prev)
        x0, _ = self._predict_x0_and_eps(model_output, sample, abar)
        alpha = abar / abar_prev
        beta = 1 - alpha
        x0_coeff = abar_prev.sqrt() * beta / (1 - abar)
        sample_coeff = alpha.sqrt() * (1 - abar_prev) / (1 - abar)
        prev = x0_coeff.to(sample.dtype) * x0 + sample_coeff.to(sample.dtype) * sample
        if _as_int_timestep(t, "t") > 0:
            variance = ((1 - abar_prev) / (1 - abar) * beta).clamp(min=1e-20)
            noise = self.sample_noise(
                sample.shape, generator=generator, device=sample.device, dtype=sample.dtype
            )
            prev = prev + variance.sqrt().to(sample.dtype) * noise
        return prev

    def ddim_step(
        self,
        model_output: Tensor,
        t: int | Tensor,
        t_prev: int | Tensor,
        sample: Tensor,
        eta: float = 0.0,
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """One DDIM step ``x_t -> x_{t_prev}`` (``set_alpha_to_one=True``: ``abar_{-1} = 1``).

        Args:
            model_output: Denoiser output at ``t``, same shape as ``sample``.
            t: Current timestep in ``[0, N)``.
            t_prev: Timestep reached by the step, in ``[-1, t)``.
            sample: Current noisy sample ``x_t``.
            eta: Stochasticity (0 = deterministic DDIM, 1 = DDPM-like variance), >= 0.
            generator: Random generator for the ``eta > 0`` noise (global RNG when ``None``).

        Returns:
            ``x_{t_prev}``, same shape and dtype as ``sample``.
        """
        if not eta >= 0:
            raise ValueError(f"eta must be >= 0, got {eta}")
        abar, abar_prev = self._step_alphas(t, t_prev)
        x0, eps = self._predict_x0_and_eps(model_output, sample, abar)
        variance = (1 - abar_prev) / (1 - abar) * (1 - abar / abar_prev)
        std = eta * variance.sqrt()
        # Clamp: with eta > 1 the direction term would take the root of a negative number.
        direction = (1 - abar_prev - std**2).clamp(min=0).sqrt()
        prev = abar_prev.sqrt().to(sample.dtype) * x0 + direction.to(sample.dtype) * eps
        if eta > 0:
            noise = self.sample_noise(
                sample.shape, generator=generator, device=sample.device, dtype=sample.dtype
            )
            prev = prev + std.to(sample.dtype) * noise
        return prev

    def sample(
        self,
        denoise_fn: DenoiseFn,
        shape: Sequence[int],
        *,
        num_inference_steps: int,
        sampler: str = "ddim",
        generator: torch.Generator | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
        eta: float = 0.0,
    ) -> Tensor:
        """Run the reverse chain from ``N(0, I)`` noise drawn with ``generator``.

        Args:
            denoise_fn: ``denoise_fn(sample (B, ...), t (B,) int64) -> model_output (B, ...)``;
                conditioning goes in through a closure.
            shape: Sample shape ``(B, ...)``, e.g. ``(B, H, A)`` for action chunks.
            num_inference_steps: Number of reverse steps in ``[1, N]``.
            sampler: ``"ddim"`` or ``"ddpm"``.
            generator: Random generator for the initial noise and any step noise.
            device: Device of the chain (defaults to the buffers' device).
            dtype: Dtype of the chain (defaults to ``torch.get_default_dtype()``).
            eta: DDIM stochasticity (ignored by DDPM).

        Returns:
            Final sample ``x_0`` of ``shape``.
        """
        if sampler not in SAMPLERS:
            raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
        if len(shape) < 1 or any(int(s) < 0 for s in shape):
            raise ValueError(f"shape must be a non-empty sequence of sizes (B, ...), got {shape}")
        timesteps = self._leading_timesteps(num_inference_steps).tolist()
        x = self.sample_noise(shape, generator=generator, device=device, dtype=dtype)
        for i, t in enumerate(timesteps):
            t_prev = timesteps[i + 1] if i + 1 < len(timesteps) else -1
            t_batch = torch.full((x.shape[0],), t, dtype=torch.long, device=x.device)
            model_output = denoise_fn(x, t_batch)
            if sampler == "ddim":
                x = self.ddim_step(model_output, t, t_prev, x, eta=eta, generator=generator)
            else:
                x = self.ddpm_step(model_output, t, x, generator, t_prev=t_prev)
        return x
