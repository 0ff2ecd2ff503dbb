"""Validation of the inputs shared by all denoisers: noisy actions, diffusion step, observations."""

from __future__ import annotations

import torch


def check_denoiser_inputs(
    sample: torch.Tensor,
    timestep: torch.Tensor | int | float,
    obs: torch.Tensor,
    *,
    horizon: int | None,
    action_dim: int,
    n_obs_steps: int,
    obs_dim: int,
) -> torch.Tensor:
    """Checks the denoiser inputs and returns one diffusion step per batch element.

    Args:
        sample: Noisy action chunk, shape (B, H, A), floating point.
        timestep: Diffusion step, a Python number, a 0-d tensor or a (B,) tensor.
        obs: Observation history, shape (B, To, Do).
        horizon: Expected H, or None when any horizon is accepted.
        action_dim: Expected A.
        n_obs_steps: Expected To.
        obs_dim: Expected Do.

    Returns:
        Diffusion steps as a (B,) tensor in ``sample``'s dtype on ``sample``'s device.

    Raises:
        TypeError: If ``sample``/``obs`` are not floating-point tensors.
        ValueError: If a shape differs from the expected one.
    """
    if not isinstance(sample, torch.Tensor) or not sample.is_floating_point():
        raise TypeError(
            f"sample must be a floating-point torch.Tensor, got {type(sample).__name__}"
        )
    if sample.ndim != 3 or sample.shape[-1] != action_dim:
        raise ValueError(f"sample must have shape (B, H, {action_dim}), got {tuple(sample.shape)}")
    if horizon is not None and sample.shape[1] != horizon:
        raise ValueError(f"sample must have horizon H={horizon}, got {sample.shape[1]}")
    batch = sample.shape[0]
    if not isinstance(obs, torch.Tensor) or not obs.is_floating_point():
        raise TypeError(f"obs must be a floating-point torch.Tensor, got {type(obs).__name__}")
    if obs.shape != (batch, n_obs_steps, obs_dim):
        raise ValueError(
            f"obs must have shape (B={batch}, To={n_obs_steps}, Do={obs_dim}), "
            f"got {tuple(obs.shape)}"
        )
    if not isinstance(timestep, torch.Tensor):
        if isinstance(timestep, bool) or not isinstance(timestep, (int, float)):
            raise TypeError(f"timestep must be a number or a tensor, got {type(timestep).__name__}")
        timestep = torch.tensor(timestep)
    if timestep.ndim == 0:
        timestep = timestep.expand(batch)
    elif timestep.shape != (batch,):
        raise ValueError(
            f"timestep must be a scalar or have shape (B={batch},), got {tuple(timestep.shape)}"
        )
    return timestep.to(device=sample.device, dtype=sample.dtype)
