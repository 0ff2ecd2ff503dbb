"""Self-contained policy snapshots for evaluation (weights + normalizer + config), via TorchRL.

A snapshot is a ``torchrl.checkpoint.Checkpoint`` archive (one ZIP file, written atomically,
tensors stored as TensorDict memmaps and read without unpickling) holding one component,
``policy`` (the state dict of a :class:`~kan_policy.agents.chunked_policy.ChunkedPolicy`,
normalizer included), and manifest metadata ``kan_policy`` with the policy type, its config and
provenance (step, training seed, env id). Loading rebuilds the policy through the policy-type
registry (:mod:`~kan_policy.agents.policy_types`); snapshots written before the type was recorded
are diffusion policies. A policy whose model acts in another action representation
(:class:`~kan_policy.agents.action_codec_policy.ActionCodecPolicy`) is stored as its model plus
the codec (``action_codec`` in the metadata) and loads behind it again, emitting env actions;
snapshots without the entry act in env actions (identity).
Every file's size and SHA-256 are recorded and checked on load
(:mod:`~kan_policy.agents.checkpoint_integrity`), and non-finite weights are refused, so a
corrupt snapshot raises ``ValueError`` naming it instead of loading zeros or NaN.
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torchrl.checkpoint import Checkpoint, CheckpointError

from kan_policy.agents.action_codec import codec_from_dict
from kan_policy.agents.action_codec_policy import split_action_codec, with_action_codec
from kan_policy.agents.checkpoint_integrity import VerifiedCheckpoint
from kan_policy.agents.chunked_policy import ChunkedPolicy
from kan_policy.agents.policy_types import get_policy_type

SNAPSHOT_FORMAT_VERSION = 1
_METADATA_KEY = "kan_policy"
_LEGACY_POLICY_TYPE = "diffusion"  # snapshots without a "policy_type" entry


def save_policy_snapshot(
    policy: ChunkedPolicy, path: str | Path, *, info: Mapping[str, Any] | None = None
) -> Path:
    """Write ``policy`` (use the EMA copy for evaluation) as a self-contained snapshot.

    Args:
        policy: The policy to save; its config (the model's, behind an action codec) and its
            action codec are stored in the manifest.
        path: Destination file (conventionally ``*.ckpt``); replaced atomically if present.
        info: Extra JSON-compatible provenance (e.g. ``{"step": 5000, "train_seed": 0}``).

    Returns:
        The written path.
    """
    model, codec = split_action_codec(policy)
    metadata = {
        _METADATA_KEY: {
            "format_version": SNAPSHOT_FORMAT_VERSION,
            "policy_type": model.POLICY_TYPE,
            "policy_config": model.config.to_dict(),
            "action_codec": codec.to_dict(),
            "info": dict(info or {}),
        }
    }
    path = Path(path)
    return VerifiedCheckpoint(format="archive", policy=model).save(path, metadata=metadata)


def read_snapshot_metadata(path: str | Path) -> dict[str, Any]:
    """Read a snapshot's ``kan_policy`` metadata without loading tensors.

    Raises:
        FileNotFoundError: If ``path`` does not exist.
        ValueError: If ``path`` is not a kan-policy snapshot or its manifest is corrupt.
    """
    try:
        manifest = Checkpoint.manifest(path)
    except CheckpointError as error:
        raise ValueError(f"{path} is not a readable kan-policy policy snapshot: {error}") from error
    metadata = manifest.get("metadata", {}).get(_METADATA_KEY)
    if not isinstance(metadata, dict) or "policy_config" not in metadata:
        raise ValueError(f"{path} is a TorchRL checkpoint but not a kan-policy policy snapshot")
    if metadata.get("format_version") != SNAPSHOT_FORMAT_VERSION:
        raise ValueError(
            f"{path} has snapshot format {metadata.get('format_version')!r}; this version reads "
            f"{SNAPSHOT_FORMAT_VERSION}"
        )
    return metadata


def load_policy_snapshot(
    path: str | Path,
    *,
    expected_env_id: str | None = None,
    expected_variant: str | None = None,
    map_location: str | torch.device | None = None,
) -> tuple[ChunkedPolicy, dict[str, Any]]:
    """Rebuild a policy from a snapshot.

    Args:
        path: A file written by :func:`save_policy_snapshot`.
        expected_env_id: If given, the snapshot must have been trained for this env.
        expected_variant: If given, the snapshot must hold this variant (e.g. ``"kp_c"``).
        map_location: Device for the tensors.

    Returns:
        ``(policy in eval mode, metadata)``; the policy emits env actions (behind the stored
        action codec, if any: ``policy.config`` is then its model's).

    Raises:
        ValueError: Wrong file, an unregistered policy type, another env or variant, a corrupted
            payload (truncated or altered files, a broken archive), non-finite weights or an
            action codec that does not fit the config; the message names ``path``.
    """
    metadata = read_snapshot_metadata(path)
    try:
        policy_type = get_policy_type(metadata.get("policy_type", _LEGACY_POLICY_TYPE))
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None
    config = policy_type.config_from_dict(metadata["policy_config"])
    if expected_env_id is not None and config.env_id != expected_env_id:
        raise ValueError(f"{path} was trained for env {config.env_id!r}, not {expected_env_id!r}")
    if expected_variant is not None and config.variant != expected_variant:
        raise ValueError(f"{path} holds variant {config.variant!r}, not {expected_variant!r}")
    policy = policy_type.instantiate(config)
    try:
        VerifiedCheckpoint(policy=policy).load(path, map_location=map_location)
    except (CheckpointError, RuntimeError, KeyError, OSError, zipfile.BadZipFile) as error:
        raise ValueError(f"could not load the weights of {path}: {error}") from error
    non_finite = [
        k
        for k, v in policy.state_dict().items()
        if v.is_floating_point() and not v.isfinite().all()
    ]
    if non_finite:
        raise ValueError(
            f"{path} holds non-finite (NaN/inf) values in {non_finite[:5]}; refusing it"
        )
    if map_location is not None:
        policy.to(map_location)
    if "action_codec" in metadata:
        try:
            policy = with_action_codec(policy, codec_from_dict(metadata["action_codec"]))
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from None
    return policy.eval(), metadata
