"""On-disk demonstration datasets: layout, writing, and validated reading.

A dataset is a directory ``ROOT/<name>/`` holding a TensorDict memory map (``td.memmap_``: one
``meta.json`` per nested level and one ``<key>.memmap`` file per tensor) plus ``metadata.json``.
Rows are environment steps of successful episodes, concatenated episode after episode. The
sizes and the recorded ``info`` entries are the task's (:class:`DatasetLayout`):

======================  ========  ===============  =================================================
key                     dtype     shape per row    meaning
======================  ========  ===============  =================================================
observation             float32   (obs_dim,)       observation the action was chosen from (a dict
                                                   observation flattened in the task's order)
action                  float32   (action_dim,)    action sent to ``env.step``
state                   float64   (state_dim,)     privileged state: the task's ``state_keys``
                                                   info entries before the step, concatenated
episode                 int64     ()               episode index 0..n_episodes-1
step                    int64     ()               step index within the episode, from 0
next.observation        float32   (obs_dim,)       observation after the step
next.reward             float32   (1,)             reward of the step
next.done               bool      (1,)             True exactly on the last row of each episode
next.terminated         bool      (1,)             env reported termination (success)
next.truncated          bool      (1,)             episode cut by a time limit
next.<info key>         declared  declared         each of the task's ``demo_info_keys`` after
                                                   the step
======================  ========  ===============  =================================================

``metadata.json`` holds ``format_version``, ``env_id``, ``source``, ``obs_dim``, ``action_dim``,
``state_dim``, ``info_columns`` (key, shape, dtype, unit of each ``next.<info key>``), the
observation/action layouts, ``n_episodes``, ``n_steps``, ``episode_lengths``, ``checksums``
(SHA-256 of each column's file) and source-specific fields (expert name/version, seeds
attempted/used, episodes attempted/succeeded). Loading checks every column's dtype, shape, byte
size and checksum against the layout and the metadata, and that float columns are finite.
Datasets written before ``state_dim``/``info_columns`` existed take them from their task; those
written before ``checksums`` existed get every check but that one. Writes are atomic: the
dataset is built in a hidden sibling directory and moved into place with ``os.replace``.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from kan_policy.envs.file_digest import file_sha256
from kan_policy.envs.task_registry import InfoField, TaskSpec, get_task

DATASET_FORMAT_VERSION = 1
METADATA_FILE = "metadata.json"
# Columns that are derived when episodes are concatenated, not recorded per episode.
_DERIVED_COLUMNS = ("episode", "step", "next.done")


@dataclass(frozen=True)
class DatasetLayout:
    """Sizes and recorded ``info`` entries of a dataset, hence its columns.

    Attributes:
        obs_dim: Observation size.
        action_dim: Action size.
        state_dim: Size of the privileged ``state`` column.
        info_fields: The ``info`` entries recorded as ``next.<key>`` columns.
    """

    obs_dim: int
    action_dim: int
    state_dim: int
    info_fields: tuple[InfoField, ...]

    @classmethod
    def of_task(cls, task: TaskSpec) -> DatasetLayout:
        """The layout of a task's datasets."""
        return cls(
            task.obs_dim,
            task.action_dim,
            task.state_dim,
            tuple(task.info_field(k) for k in task.demo_info_keys),
        )

    @classmethod
    def from_metadata(cls, metadata: Mapping[str, Any], where: Path) -> DatasetLayout:
        """The layout a dataset's metadata describes (its task's where the fields predate it).

        Raises:
            CorruptDatasetError: Fields missing and the task is not registered.
        """
        if "info_columns" in metadata and "state_dim" in metadata:
            info = tuple(
                InfoField(c["key"], tuple(c["shape"]), c["dtype"], c.get("unit", "1"))
                for c in metadata["info_columns"]
            )
            state_dim = int(metadata["state_dim"])
        else:
            try:
                task_layout = cls.of_task(get_task(metadata.get("env_id")))
            except ValueError as err:
                raise CorruptDatasetError(
                    f"{where}: no 'info_columns'/'state_dim' and no registered task to take them "
                    f"from ({err})"
                ) from None
            info, state_dim = task_layout.info_fields, task_layout.state_dim
        return cls(int(metadata["obs_dim"]), int(metadata["action_dim"]), state_dim, info)

    def metadata(self) -> dict[str, Any]:
        """The format fields of ``metadata.json``."""
        return {
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "state_dim": self.state_dim,
            "info_columns": [
                {"key": f.key, "shape": list(f.shape), "dtype": f.dtype, "unit": f.unit}
                for f in self.info_fields
            ],
        }

    def columns(self) -> dict[str, tuple[np.dtype, tuple[int, ...]]]:
        """Column -> (dtype, per-row shape), in storage order."""
        f32, f64, b = np.dtype(np.float32), np.dtype(np.float64), np.dtype(np.bool_)
        i64 = np.dtype(np.int64)
        columns = {
            "observation": (f32, (self.obs_dim,)),
            "action": (f32, (self.action_dim,)),
            "state": (f64, (self.state_dim,)),
            "episode": (i64, ()),
            "step": (i64, ()),
            "next.observation": (f32, (self.obs_dim,)),
            "next.reward": (f32, (1,)),
            "next.done": (b, (1,)),
            "next.terminated": (b, (1,)),
            "next.truncated": (b, (1,)),
        }
        for info in self.info_fields:
            columns[f"next.{info.key}"] = (np.dtype(info.dtype), info.shape)
        return columns

    def episode_columns(self) -> tuple[str, ...]:
        """The columns an episode record carries (all but the derived episode/step/done)."""
        return tuple(k for k in self.columns() if k not in _DERIVED_COLUMNS)


class CorruptDatasetError(ValueError):
    """A dataset directory exists but its files or metadata are inconsistent."""


def concat_episodes(
    episodes: Sequence[Mapping[str, np.ndarray]], layout: DatasetLayout | None = None
) -> dict[str, np.ndarray]:
    """Concatenate per-episode columns into dataset rows and add ``episode``/``step``/``next.done``.

    Args:
        episodes: One mapping per episode with every episode column of ``layout`` (without a
            layout: the keys of the first episode, which every episode must have, including
            ``action``); each array has shape ``(T_i, *row_shape)`` with the same ``T_i >= 1``
            within an episode.
        layout: The dataset layout, whose dtypes the columns get; None keeps the given dtypes.

    Returns:
        Mapping column -> array of shape ``(sum T_i, *row_shape)``.

    Raises:
        ValueError: No episodes, a missing key, an empty episode, or inconsistent lengths.
    """
    if len(episodes) == 0:
        raise ValueError("episodes must contain at least one episode, got an empty sequence")
    keys = layout.episode_columns() if layout is not None else tuple(episodes[0])
    if "action" not in keys:
        raise ValueError(f"episodes must have an 'action' column, got {list(keys)}")
    dtypes = {k: d for k, (d, _) in layout.columns().items()} if layout is not None else {}
    lengths = []
    for i, episode in enumerate(episodes):
        missing = [k for k in keys if k not in episode]
        if missing:
            raise ValueError(f"episodes[{i}] lacks columns {missing}")
        n = len(episode["action"])
        bad = {k: len(episode[k]) for k in keys if len(episode[k]) != n}
        if n == 0 or bad:
            raise ValueError(f"episodes[{i}] must have one length >= 1 for all columns: {bad or 0}")
        lengths.append(n)
    columns = {
        k: np.concatenate([np.asarray(e[k], dtype=dtypes.get(k)) for e in episodes]) for k in keys
    }
    lengths_arr = np.asarray(lengths, dtype=np.int64)
    columns["episode"] = np.repeat(np.arange(len(episodes), dtype=np.int64), lengths_arr)
    columns["step"] = np.concatenate([np.arange(n, dtype=np.int64) for n in lengths])
    done = np.zeros((int(lengths_arr.sum()), 1), dtype=np.bool_)
    done[np.cumsum(lengths_arr) - 1] = True
    columns["next.done"] = done
    return columns


def write_dataset(
    columns: Mapping[str, np.ndarray],
    metadata: Mapping[str, Any],
    path: str | os.PathLike,
    layout: DatasetLayout | None = None,
) -> Path:
    """Write dataset rows and metadata to ``path`` atomically, replacing any dataset there.

    Args:
        columns: Every column of the layout (as from :func:`concat_episodes`), each of shape
            ``(N, *row_shape)``.
        metadata: Source-specific fields (at least ``env_id`` and ``source``); the format fields
            (``format_version``, the layout's, the observation/action layouts, ``n_steps``,
            ``n_episodes``, ``episode_lengths``) are derived here and override same-named entries.
        path: Dataset directory ``ROOT/<name>``.
        layout: The layout; None: that of the registered task ``metadata["env_id"]``.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: Missing keys, an unregistered task without a layout, or shapes/dtypes that
            do not match the layout.
    """
    path = Path(path)
    for key in ("env_id", "source"):
        if key not in metadata:
            raise ValueError(f"metadata must contain {key!r}")
    task = get_task(metadata["env_id"]) if layout is None else None
    layout = DatasetLayout.of_task(task) if task is not None else layout
    arrays = _checked_columns(columns, layout)
    lengths = np.bincount(arrays["episode"]).tolist()
    full_metadata = {
        **metadata,
        **(task.layout_metadata() if task is not None else {}),
        **layout.metadata(),
        "format_version": DATASET_FORMAT_VERSION,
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
        full_metadata["checksums"] = {
            c: file_sha256(_column_file(tmp, c)) for c in layout.columns()
        }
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
        nested keys of its layout's columns, and the parsed ``metadata.json``.

    Raises:
        FileNotFoundError: The directory, ``metadata.json``, a ``meta.json`` or a ``.memmap``
            file is missing (the message names it).
        CorruptDatasetError: Unreadable JSON, a wrong format version, a column whose dtype,
            shape, size or checksum disagrees with the layout and metadata, non-finite values,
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
    for key in ("n_steps", "n_episodes", "obs_dim", "action_dim", "episode_lengths"):
        if key not in metadata:
            raise CorruptDatasetError(f"{path / METADATA_FILE}: missing field {key!r}")
    columns = DatasetLayout.from_metadata(metadata, path / METADATA_FILE).columns()
    for column, (dtype, row_shape) in columns.items():
        _check_memmap_file(path, column, dtype, [metadata["n_steps"], *row_shape], metadata)
    rows = TensorDict.load_memmap(path)
    _check_rows(rows, metadata, path)
    for column, (dtype, _) in columns.items():
        values = rows[tuple(column.split("."))]
        if dtype.kind == "f" and not torch.isfinite(values).all():
            raise CorruptDatasetError(
                f"{_column_file(path, column)} (key {column!r}) holds NaN or inf values"
            )
    return rows, metadata


def _checked_columns(
    columns: Mapping[str, np.ndarray], layout: DatasetLayout
) -> dict[str, np.ndarray]:
    spec = layout.columns()
    missing = [k for k in spec if k not in columns]
    if missing:
        raise ValueError(f"columns lacks keys {missing}")
    n = len(columns["action"])
    out = {}
    for key, (dtype, row_shape) in spec.items():
        array = np.asarray(columns[key])
        expected = (n, *row_shape)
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


def _check_memmap_file(
    path: Path, column: str, dtype: np.dtype, shape: list[int], metadata: Mapping[str, Any]
) -> None:
    data_file = _column_file(path, column)
    meta_file = data_file.parent / "meta.json"
    entry = _read_json(meta_file).get(data_file.stem)
    if not isinstance(entry, dict) or "shape" not in entry or "dtype" not in entry:
        raise CorruptDatasetError(f"{meta_file} has no tensor entry for key {column!r}")
    if not data_file.is_file():
        raise FileNotFoundError(f"dataset file missing for key {column!r}: {data_file}")
    if entry["dtype"] != f"torch.{dtype.name}":
        raise CorruptDatasetError(
            f"{meta_file}: key {column!r} has dtype {entry['dtype']!r}, the layout's is "
            f"'torch.{dtype.name}'"
        )
    if entry["shape"] != shape:
        raise CorruptDatasetError(
            f"{meta_file}: key {column!r} has shape {entry['shape']}, expected {shape} "
            f"(n_steps, per-row shape) from {METADATA_FILE}"
        )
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
