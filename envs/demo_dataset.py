"""On-disk demonstration datasets: format, validation, and the TorchRL replay-buffer class.

A dataset is a directory ``ROOT/<name>/`` holding a TensorDict memory map (``td.memmap_``: one
``meta.json`` per nested level and one ``<key>.memmap`` file per tensor) plus ``metadata.json``.
Rows are environment steps of successful episodes, concatenated episode after episode:

======================  ========  ===============  =================================================
key                     dtype     shape per row    meaning
======================  ========  ===============  =================================================
observation             float32   (obs_dim,)       observation the action was chosen from
action                  float32   (2,)             action sent to ``env.step`` (target agent px)
state                   float64   (5,)             privileged state [ax, ay, bx, by, angle]
episode                 int64     ()               episode index 0..n_episodes-1
step                    int64     ()               step index within the episode, from 0
next.observation        float32   (obs_dim,)       observation after the step
next.reward             float32   (1,)             reward of the step
next.done               bool      (1,)             True exactly on the last row of each episode
next.terminated         bool      (1,)             env reported termination (success)
next.truncated          bool      (1,)             episode cut by a time limit
next.coverage           float64   ()               goal coverage after the step, in [0, 1]
next.is_success         bool      ()               coverage > success threshold after the step
next.agent_pos          float64   (2,)             agent position after the step (px)
======================  ========  ===============  =================================================

``metadata.json`` holds ``format_version``, ``env_id``, ``source``, ``obs_dim``, ``action_dim``,
``n_episodes``, ``n_steps``, ``episode_lengths``, ``checksums`` (SHA-256 of each column's file)
and source-specific fields (expert name/version, seeds attempted/used, episodes
attempted/succeeded). Loading checks every column's dtype, shape, byte size and checksum against
this table and the metadata, and that float columns are finite; datasets written before
``checksums`` existed get every check but that one. Writes are atomic: the dataset is built in a
hidden sibling directory and moved into place with ``os.replace``.
"""

from __future__ import annotations

import json
import os
import shutil
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data.datasets.common import BaseDatasetExperienceReplay
from torchrl.data.replay_buffers import ImmutableDatasetWriter, TensorStorage

from kan_policy.envs.dataset_catalog import DATASET_PREFIX, default_dataset_root, parse_dataset_name
from kan_policy.envs.file_digest import file_sha256

DATASET_FORMAT_VERSION = 1
METADATA_FILE = "metadata.json"
ACTION_DIM = 2
STATE_DIM = 5

# column -> (dtype, per-row shape); "obs" stands for (obs_dim,).
COLUMNS: dict[str, tuple[np.dtype, tuple[int, ...] | str]] = {
    "observation": (np.dtype(np.float32), "obs"),
    "action": (np.dtype(np.float32), (ACTION_DIM,)),
    "state": (np.dtype(np.float64), (STATE_DIM,)),
    "episode": (np.dtype(np.int64), ()),
    "step": (np.dtype(np.int64), ()),
    "next.observation": (np.dtype(np.float32), "obs"),
    "next.reward": (np.dtype(np.float32), (1,)),
    "next.done": (np.dtype(np.bool_), (1,)),
    "next.terminated": (np.dtype(np.bool_), (1,)),
    "next.truncated": (np.dtype(np.bool_), (1,)),
    "next.coverage": (np.dtype(np.float64), ()),
    "next.is_success": (np.dtype(np.bool_), ()),
    "next.agent_pos": (np.dtype(np.float64), (2,)),
}
# Columns an episode record carries; episode/step/done are derived when episodes are concatenated.
EPISODE_COLUMNS = tuple(k for k in COLUMNS if k not in ("episode", "step", "next.done"))


class CorruptDatasetError(ValueError):
    """A dataset directory exists but its files or metadata are inconsistent."""


def concat_episodes(episodes: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Concatenate per-episode columns into dataset rows and add ``episode``/``step``/``next.done``.

    Args:
        episodes: One mapping per episode with every key of :data:`EPISODE_COLUMNS`; each array
            has shape ``(T_i, *row_shape)`` with the same ``T_i >= 1`` within an episode.

    Returns:
        Mapping column -> array of shape ``(sum T_i, *row_shape)`` with the dtypes of
        :data:`COLUMNS`.

    Raises:
        ValueError: No episodes, a missing key, an empty episode, or inconsistent lengths.
    """
    if len(episodes) == 0:
        raise ValueError("episodes must contain at least one episode, got an empty sequence")
    lengths = []
    for i, episode in enumerate(episodes):
        missing = [k for k in EPISODE_COLUMNS if k not in episode]
        if missing:
            raise ValueError(f"episodes[{i}] lacks columns {missing}")
        n = len(episode["action"])
        bad = {k: len(episode[k]) for k in EPISODE_COLUMNS if len(episode[k]) != n}
        if n == 0 or bad:
            raise ValueError(f"episodes[{i}] must have one length >= 1 for all columns: {bad or 0}")
        lengths.append(n)
    columns = {
        k: np.concatenate([np.asarray(e[k], dtype=COLUMNS[k][0]) for e in episodes])
        for k in EPISODE_COLUMNS
    }
    lengths_arr = np.asarray(lengths, dtype=np.int64)
    columns["episode"] = np.repeat(np.arange(len(episodes), dtype=np.int64), lengths_arr)
    columns["step"] = np.concatenate([np.arange(n, dtype=np.int64) for n in lengths])
    done = np.zeros((int(lengths_arr.sum()), 1), dtype=np.bool_)
    done[np.cumsum(lengths_arr) - 1] = True
    columns["next.done"] = done
    return columns


def write_dataset(
    columns: Mapping[str, np.ndarray], metadata: Mapping[str, Any], path: str | os.PathLike
) -> Path:
    """Write dataset rows and metadata to ``path`` atomically, replacing any dataset there.

    Args:
        columns: Every key of :data:`COLUMNS` (as from :func:`concat_episodes`), each of shape
            ``(N, *row_shape)``.
        metadata: Source-specific fields (at least ``env_id`` and ``source``); the format fields
            (``format_version``, ``obs_dim``, ``action_dim``, ``n_steps``, ``n_episodes``,
            ``episode_lengths``) are derived here and override same-named entries.
        path: Dataset directory ``ROOT/<name>``.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: Missing keys or shapes/dtypes that do not match the format.
    """
    path = Path(path)
    for key in ("env_id", "source"):
        if key not in metadata:
            raise ValueError(f"metadata must contain {key!r}")
    arrays = _checked_columns(columns)
    lengths = np.bincount(arrays["episode"]).tolist()
    full_metadata = {
        **metadata,
        "format_version": DATASET_FORMAT_VERSION,
        "obs_dim": int(arrays["observation"].shape[1]),
        "action_dim": ACTION_DIM,
        "n_steps": len(arrays["action"]),
        "n_episodes": len(lengths),
        "episode_lengths": lengths,
    }
    td = TensorDict(
        {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in arrays.items()},
        batch_size=[len(arrays["action"])],
    ).unflatten_keys(".")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        td.memmap_(tmp)
        full_metadata["checksums"] = {c: file_sha256(_column_file(tmp, c)) for c in COLUMNS}
        (tmp / METADATA_FILE).write_text(json.dumps(full_metadata, indent=1))
        replace_directory(tmp, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


def replace_directory(src: Path, dest: Path) -> None:
    """Move directory ``src`` to ``dest``, replacing ``dest`` if it exists.

    Args:
        src: A complete directory on the same filesystem as ``dest``.
        dest: Target path; an existing directory there is removed after the swap.
    """
    if dest.exists():
        old = dest.with_name(f".{dest.name}.old-{os.getpid()}")
        shutil.rmtree(old, ignore_errors=True)
        os.replace(dest, old)
        os.replace(src, dest)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(src, dest)


def read_dataset(path: str | os.PathLike) -> tuple[TensorDict, dict[str, Any]]:
    """Validate a dataset directory and memory-map it.

    Args:
        path: Dataset directory ``ROOT/<name>``.

    Returns:
        ``(rows, metadata)``: a memory-mapped TensorDict of batch size ``[n_steps]`` with the
        nested keys of :data:`COLUMNS`, and the parsed ``metadata.json``.

    Raises:
        FileNotFoundError: The directory, ``metadata.json``, a ``meta.json`` or a ``.memmap``
            file is missing (the message names it).
        CorruptDatasetError: Unreadable JSON, a wrong format version, a column whose dtype,
            shape, size or checksum disagrees with the format and metadata, non-finite values,
            or lengths/indices that disagree with the metadata (the message names file and key).
    """
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f"dataset directory not found: {path}")
    metadata = _read_json(path / METADATA_FILE)
    if metadata.get("format_version") != DATASET_FORMAT_VERSION:
        raise CorruptDatasetError(
            f"{path / METADATA_FILE}: format_version must be {DATASET_FORMAT_VERSION}, "
            f"got {metadata.get('format_version')!r}"
        )
    for key in ("n_steps", "n_episodes", "obs_dim", "episode_lengths"):
        if key not in metadata:
            raise CorruptDatasetError(f"{path / METADATA_FILE}: missing field {key!r}")
    for column in COLUMNS:
        _check_memmap_file(path, column, metadata)
    rows = TensorDict.load_memmap(path)
    _check_rows(rows, metadata, path)
    for column, (dtype, _) in COLUMNS.items():
        values = rows[tuple(column.split("."))]
        if dtype.kind == "f" and not torch.isfinite(values).all():
            raise CorruptDatasetError(
                f"{_column_file(path, column)} (key {column!r}) holds NaN or inf values"
            )
    return rows, metadata


class KPDemoExperienceReplay(BaseDatasetExperienceReplay):
    """Replay buffer over a project demonstration dataset, for ``load_dataset("kp:<name>")``.

    Rows have batch size ``[n_steps]`` and the keys listed in :mod:`kan_policy.envs.demo_dataset`;
    samplers such as ``SliceSampler(traj_key="episode")`` or the ``Sequence`` sample unit (which
    reads ``("next", "done")``) give fixed-length windows. The storage is read-only
    (``ImmutableDatasetWriter``).

    Args:
        dataset_id: Dataset name, e.g. ``"pusht_expert"``.
        batch_size: Default number of elements per ``sample()``.
        root: Folder holding the datasets; default :func:`default_dataset_root`.
        generate: If the dataset is missing and this is True, collect it with the scripted expert
            (expert datasets only); if False, raise ``FileNotFoundError`` with the command to run.
        generate_episodes: Successful episodes to collect when generating.
        generate_seed: Collection seed when generating.
        generate_workers: Worker processes when generating.
        **replay_buffer_kwargs: Forwarded to ``TensorDictReplayBuffer`` (``sampler``,
            ``sample_unit``, ``transform``, ``collate_fn``, ``prefetch``, ``generator``...).

    Attributes:
        metadata: The parsed ``metadata.json``.
    """

    def __init__(
        self,
        dataset_id: str,
        batch_size: int | None = None,
        *,
        root: str | os.PathLike | None = None,
        generate: bool = False,
        generate_episodes: int = 200,
        generate_seed: int = 0,
        generate_workers: int = 2,
        **replay_buffer_kwargs: Any,
    ):
        for forbidden in ("storage", "writer"):
            if forbidden in replay_buffer_kwargs:
                raise TypeError(f"{forbidden}= is fixed by KPDemoExperienceReplay; do not pass it")
        self.dataset_id = dataset_id
        self.root = Path(root) if root is not None else default_dataset_root()
        if not self._is_downloaded():
            if not generate:
                raise FileNotFoundError(self._missing_message(generate_episodes, generate_seed))
            self._generate(generate_episodes, generate_seed, generate_workers)
        rows, self.metadata = read_dataset(self.data_path)
        self._warn_if_stale()
        super().__init__(
            storage=TensorStorage(rows),
            writer=ImmutableDatasetWriter(),
            batch_size=batch_size,
            **replay_buffer_kwargs,
        )

    @property
    def data_path_root(self) -> Path:
        """Folder holding the datasets."""
        return self.root

    @property
    def data_path(self) -> Path:
        """This dataset's directory."""
        return self.root / self.dataset_id

    def _is_downloaded(self) -> bool:
        return self.data_path.is_dir()

    def _missing_message(self, episodes: int, seed: int) -> str:
        from kan_policy.envs.demo_collection import collect_demos_command

        head = f"dataset '{DATASET_PREFIX}:{self.dataset_id}' not found at {self.data_path}."
        try:
            env_id, source = parse_dataset_name(self.dataset_id)
        except ValueError as err:
            return f"{head} {err}"
        if source == "human":
            return (
                f"{head} Import Diffusion Policy's pusht_cchi_v7_replay.zarr with "
                f"kan_policy.envs.pusht.dp_zarr.import_pusht_zarr(zarr_path, env_id={env_id!r}, "
                f"root={str(self.root)!r})."
            )
        command = collect_demos_command(env_id, episodes, seed, self.root)
        return f"{head} Generate it with:\n  {command}\nor pass generate=True."

    def _warn_if_stale(self) -> None:
        """Warns when an expert dataset was collected by another version of the expert."""
        if self.metadata.get("source") != "expert":
            return
        from kan_policy.envs.demo_collection import collect_demos_command, expert_policy_spec

        env_id = self.metadata["env_id"]
        try:
            expert = expert_policy_spec(env_id)
        except ValueError:  # data of a user's own env and policy
            return
        stored, current = self.metadata.get("expert_version"), expert.version
        if self.metadata.get("expert") == expert.name and stored != current:
            command = collect_demos_command(
                env_id, self.metadata["n_episodes"], self.metadata["seed"], self.root
            )
            warnings.warn(
                f"{self.data_path} was collected by expert version {stored!r}; the current "
                f"expert is version {current!r}. Regenerate it with:\n  {command} --overwrite",
                UserWarning,
                stacklevel=3,
            )

    def _generate(self, episodes: int, seed: int, workers: int) -> None:
        from kan_policy.envs.demo_collection import collect_demos

        env_id, source = parse_dataset_name(self.dataset_id)
        if source != "expert":
            raise FileNotFoundError(self._missing_message(episodes, seed))
        collect_demos(env_id, episodes, seed=seed, root=self.root, workers=workers)


def _checked_columns(columns: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    missing = [k for k in COLUMNS if k not in columns]
    if missing:
        raise ValueError(f"columns lacks keys {missing}")
    n = len(columns["action"])
    obs_dim = np.asarray(columns["observation"]).shape[-1]
    out = {}
    for key, (dtype, row_shape) in COLUMNS.items():
        array = np.asarray(columns[key])
        expected = (n, obs_dim) if row_shape == "obs" else (n, *row_shape)
        if array.shape != expected:
            raise ValueError(f"columns[{key!r}] must have shape {expected}, got {array.shape}")
        if not np.can_cast(array.dtype, dtype, casting="same_kind"):
            raise ValueError(f"columns[{key!r}] must have dtype {dtype}, got {array.dtype}")
        out[key] = array.astype(dtype, copy=False)
    return out


def _read_json(file: Path) -> dict[str, Any]:
    if not file.is_file():
        raise FileNotFoundError(f"dataset file missing: {file}")
    try:
        return json.loads(file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CorruptDatasetError(f"{file} is not valid JSON: {err}") from err


def _column_file(path: Path, column: str) -> Path:
    *parents, leaf = column.split(".")
    return path.joinpath(*parents) / f"{leaf}.memmap"


def _check_memmap_file(path: Path, column: str, metadata: Mapping[str, Any]) -> None:
    data_file = _column_file(path, column)
    meta_file = data_file.parent / "meta.json"
    entry = _read_json(meta_file).get(data_file.stem)
    if not isinstance(entry, dict) or "shape" not in entry or "dtype" not in entry:
        raise CorruptDatasetError(f"{meta_file} has no tensor entry for key {column!r}")
    dtype, row_shape = COLUMNS[column]
    if entry["dtype"] != f"torch.{dtype.name}":
        raise CorruptDatasetError(
            f"{meta_file}: key {column!r} has dtype {entry['dtype']!r}, the format's is "
            f"'torch.{dtype.name}'"
        )
    row_shape = (metadata["obs_dim"],) if row_shape == "obs" else row_shape
    shape = [metadata["n_steps"], *row_shape]
    if entry["shape"] != shape:
        raise CorruptDatasetError(
            f"{meta_file}: key {column!r} has shape {entry['shape']}, expected {shape} "
            f"(n_steps, per-row shape) from {METADATA_FILE}"
        )
    if not data_file.is_file():
        raise FileNotFoundError(f"dataset file missing for key {column!r}: {data_file}")
    expected = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    actual = data_file.stat().st_size
    if actual != expected:
        raise CorruptDatasetError(
            f"{data_file} (key {column!r}) has {actual} bytes, expected {expected} for shape "
            f"{entry['shape']} {entry['dtype']}: the file is truncated or corrupt"
        )
    checksum = metadata.get("checksums", {}).get(column)
    if checksum is not None and file_sha256(data_file) != checksum:
        raise CorruptDatasetError(
            f"{data_file} (key {column!r}) does not match its SHA-256 in {METADATA_FILE}: the "
            "file was altered or is corrupt"
        )


def _check_rows(rows: TensorDict, metadata: Mapping[str, Any], path: Path) -> None:
    n_steps, obs_dim = metadata["n_steps"], metadata["obs_dim"]
    lengths = np.asarray(metadata["episode_lengths"], dtype=np.int64)
    meta_file = path / METADATA_FILE
    if rows.batch_size != torch.Size([n_steps]):
        raise CorruptDatasetError(
            f"{path}: {rows.batch_size[0]} rows but {meta_file} says n_steps={n_steps}"
        )
    if len(lengths) != metadata["n_episodes"] or lengths.sum() != n_steps or (lengths < 1).any():
        raise CorruptDatasetError(f"{meta_file}: episode_lengths disagree with n_episodes/n_steps")
    for key in ("observation", "next.observation"):
        if rows[tuple(key.split("."))].shape[-1] != obs_dim:
            raise CorruptDatasetError(f"{path}: key {key!r} does not have obs_dim={obs_dim}")
    expected_episode = np.repeat(np.arange(len(lengths)), lengths)
    expected_step = np.arange(n_steps) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    expected_done = np.zeros(n_steps, dtype=bool)
    expected_done[np.cumsum(lengths) - 1] = True
    checks = {
        "episode": (rows["episode"].numpy(), expected_episode),
        "step": (rows["step"].numpy(), expected_step),
        "next.done": (rows["next", "done"].numpy().reshape(-1), expected_done),
    }
    for key, (actual, expected) in checks.items():
        if not np.array_equal(actual, expected):
            raise CorruptDatasetError(
                f"{path}: key {key!r} disagrees with episode_lengths in {meta_file}"
            )
