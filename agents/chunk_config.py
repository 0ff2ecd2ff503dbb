"""Checks and helpers shared by the policy families' config dataclasses and policies.

Every family's config carries the protocol's chunk sizes (Do, A, H, To, Ta) and is stored in
snapshots as a dict; the rules on those sizes, on stored dicts, on size presets and on the
inputs of a policy call are the same for every family and live here once.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

import torch
from torch import Tensor, nn

_Config = TypeVar("_Config")


def check_positive_int(name: str, value: Any) -> None:
    """Raises ValueError unless ``value`` is an int >= 1 (bools are refused)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def check_chunk_sizes(config: Any) -> None:
    """The protocol's size rules: positive sizes, ``To <= H`` and ``Ta <= H - To + 1``.

    Args:
        config: Any object with ``obs_dim``, ``action_dim``, ``horizon``, ``n_obs_steps`` and
            ``n_action_steps`` attributes.

    Raises:
        ValueError: Naming the field and the bound it breaks.
    """
    for name in ("obs_dim", "action_dim", "horizon", "n_obs_steps", "n_action_steps"):
        check_positive_int(name, getattr(config, name))
    if config.n_obs_steps > config.horizon:
        raise ValueError(
            f"n_obs_steps ({config.n_obs_steps}) must be <= horizon ({config.horizon})"
        )
    max_action_steps = config.horizon - config.n_obs_steps + 1
    if config.n_action_steps > max_action_steps:
        raise ValueError(
            f"n_action_steps ({config.n_action_steps}) must be <= horizon - n_obs_steps + 1 "
            f"= {max_action_steps}"
        )


def config_from_dict(cls: type[_Config], data: Mapping[str, Any]) -> _Config:
    """``cls(**data)`` for a config dataclass; unknown keys are an error naming the valid ones."""
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"unknown policy config keys {unknown}; valid keys: {sorted(known)}")
    return cls(**data)


def resolve_preset(
    family: str,
    presets: Mapping[str, Mapping[str, Any]],
    preset: str,
    overrides: Mapping[str, Any],
) -> dict[str, Any]:
    """The network fields of ``preset`` with ``overrides`` applied.

    Args:
        family: Family name, for messages (e.g. ``"bet"``).
        presets: Preset name -> network fields (every preset has the same keys).
        preset: The chosen preset (``model.preset``).
        overrides: Fields replacing the preset's (``model.overrides``).

    Raises:
        ValueError: Unknown preset or override key (the message lists the valid ones).
    """
    if preset not in presets:
        raise ValueError(f"unknown preset {preset!r} for {family}; valid presets: {list(presets)}")
    fields = dict(presets[preset])
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise ValueError(
            f"unknown override key(s) {unknown} for {family} networks; valid keys: {sorted(fields)}"
        )
    return {**fields, **overrides}


def check_obs_history(config: Any, obs_history: Tensor) -> None:
    """A policy call's input must be ``(*B, To, Do)`` and finite.

    Raises:
        ValueError: Wrong trailing shape, or NaN/inf values.
    """
    if obs_history.shape[-2:] != (config.n_obs_steps, config.obs_dim):
        raise ValueError(
            f"obs_history must have shape (*B, {config.n_obs_steps}, {config.obs_dim}), got "
            f"{tuple(obs_history.shape)}"
        )
    if not torch.isfinite(obs_history).all():
        raise ValueError("obs_history contains NaN or inf")


def check_last_dim(name: str, x: Tensor, size: int) -> None:
    """Raises ValueError unless ``x`` ends with a dimension of ``size``."""
    if x.shape[-1] != size:
        raise ValueError(f"{name} must have last dimension {size}, got shape {tuple(x.shape)}")


def sampling_generator(module: nn.Module, seed: int | None) -> torch.Generator | None:
    """A generator seeded ``seed`` on ``module``'s device (``None``: the global RNG)."""
    if seed is None:
        return None
    device = next(module.parameters()).device
    return torch.Generator(device=device).manual_seed(int(seed))


def replace_sampling_fields(
    config: _Config, fields: tuple[str, ...], family: str, overrides: Mapping[str, Any]
) -> _Config:
    """``config`` with inference-only ``overrides`` applied (and validated by the config).

    Args:
        config: A frozen config dataclass.
        fields: The settings that may change (a policy's ``SAMPLING_FIELDS``).
        family: Family name, for the message (e.g. ``"diffusion"``).
        overrides: Field -> new value.

    Raises:
        ValueError: A field outside ``fields``, or a value the config refuses.
    """
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise ValueError(
            f"{family} policies have no sampling setting {unknown}; valid: {list(fields)}"
        )
    return dataclasses.replace(config, **overrides)


def read_window_batch(tensordict: Any, config: Any) -> tuple[Tensor, Tensor]:
    """The ``[B, H, A]`` actions and the first To ``[B, To, Do]`` observations of a window batch.

    Raises:
        ValueError: Entries of other shapes (the message names the expected ones).
    """
    action, obs = tensordict.get("action"), tensordict.get("observation")
    if action.ndim != 3 or action.shape[1:] != (config.horizon, config.action_dim):
        raise ValueError(
            f"'action' must be [B, H={config.horizon}, A={config.action_dim}], "
            f"got {tuple(action.shape)}"
        )
    if obs.ndim != 3 or obs.shape[1] < config.n_obs_steps or obs.shape[-1] != config.obs_dim:
        raise ValueError(
            f"'observation' must be [B, >= To={config.n_obs_steps}, Do={config.obs_dim}], "
            f"got {tuple(obs.shape)}"
        )
    return action, obs[:, : config.n_obs_steps]
