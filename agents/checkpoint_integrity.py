"""Integrity records for TorchRL checkpoints: each file's size and SHA-256, checked on load.

TorchRL's state-dict adapter stores tensors as TensorDict memory maps without a checksum, and a
truncated tensor file loads as zeros. :class:`VerifiedCheckpoint` (a TorchRL ``Checkpoint``)
writes ``integrity.json`` (bytes and SHA-256 of every file) into each state-dict component and,
on load, refuses a component before reading any of its tensors when a file disagrees with that
record or a tensor file is not ``numel * itemsize`` bytes long (the size check also covers files
written before the record existed). The adapter id is TorchRL's own, so the files stay readable
by a plain ``Checkpoint``.
"""

from __future__ import annotations

import json
import re
import zipfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import torch
from torchrl.checkpoint import (
    Checkpoint,
    CheckpointAdapter,
    CheckpointError,
    CheckpointOptions,
    StateDictCheckpointAdapter,
)

from kan_policy.envs.file_digest import file_sha256, stream_sha256

INTEGRITY_FILE = "integrity.json"
_TENSORDICT_META = "meta.json"


class CorruptCheckpointError(ValueError):
    """A checkpoint's files disagree with its integrity record or its tensor metadata."""


class VerifiedStateDictAdapter(StateDictCheckpointAdapter):
    """TorchRL's state-dict adapter plus an ``integrity.json`` written on save, checked on load."""

    def save(
        self, component: Any, path: Path, *, args: tuple[Any, ...], kwargs: Mapping[str, Any]
    ) -> Any:
        """Saves as TorchRL does, then records the size and SHA-256 of every file written."""
        state = super().save(component, path, args=args, kwargs=kwargs)
        files = sorted(p for p in path.rglob("*") if p.is_file())
        record = {
            p.relative_to(path).as_posix(): {"bytes": p.stat().st_size, "sha256": file_sha256(p)}
            for p in files
        }
        (path / INTEGRITY_FILE).write_text(json.dumps({"files": record}, indent=1))
        return state

    def load(self, component: Any, path: Path, **kwargs: Any) -> Any:
        """Verifies the component's files (see the module doc), then loads as TorchRL does."""
        _verify_component(_DirectoryFiles(path), str(path))
        return super().load(component, path, **kwargs)


class VerifiedCheckpoint(Checkpoint):
    """A ``Checkpoint`` whose state-dict components get :class:`VerifiedStateDictAdapter`."""

    def register(
        self,
        name: str,
        component: Any,
        *,
        adapter: CheckpointAdapter | None = None,
        options: CheckpointOptions | None = None,
    ) -> Checkpoint:
        """Registers ``component``; state-dict objects without an explicit adapter are verified."""
        if adapter is None and _is_state_dict_object(component):
            adapter = VerifiedStateDictAdapter()
        return super().register(name, component, adapter=adapter, options=options)


def verify_checkpoint(path: str | Path) -> None:
    """Checks every component of a directory or archive checkpoint without loading it.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        CorruptCheckpointError: Unreadable manifest or archive, or a file that disagrees with
            its integrity record or tensor metadata (the message names the file).
    """
    path = Path(path)
    try:
        manifest = Checkpoint.manifest(path)
    except CheckpointError as error:
        raise CorruptCheckpointError(f"{path}: unreadable checkpoint manifest ({error})") from error
    try:
        archive = None if path.is_dir() else zipfile.ZipFile(path)
        for record in manifest["components"].values():
            root = record["path"].replace("\\", "/")
            files = (
                _DirectoryFiles(path / root) if archive is None else _ArchiveFiles(archive, root)
            )
            _verify_component(files, f"{path}/{root}")
    except (zipfile.BadZipFile, OSError) as error:
        raise CorruptCheckpointError(f"{path}: unreadable checkpoint ({error})") from error


def newest_checkpoint(directory: str | Path, prefix: str = "checkpoint") -> Path | None:
    """The highest-step rotated checkpoint of ``directory``, verified, or None if there is none.

    Unlike TorchRL's ``resolve_checkpoint_path``, a corrupt newest checkpoint is an error, never
    skipped for an older one.

    Raises:
        CorruptCheckpointError: The newest checkpoint is corrupt; the message names it and the
            older checkpoints a resume could use once it is moved away.
    """
    pattern = re.compile(rf"{re.escape(prefix)}-(\d+)(\.torchrl)?")
    steps = {}
    for entry in Path(directory).iterdir():
        match = pattern.fullmatch(entry.name)
        if match:
            steps[entry] = int(match.group(1))
    if not steps:
        return None
    ordered = sorted(steps, key=steps.get, reverse=True)
    try:
        verify_checkpoint(ordered[0])
    except CorruptCheckpointError as error:
        older = ", ".join(p.name for p in ordered[1:]) or "none"
        raise CorruptCheckpointError(
            f"the newest checkpoint {ordered[0]} is corrupt: {error}. It is not skipped silently; "
            f"move it away to resume from an older one (older checkpoints: {older}), or start "
            "another run"
        ) from error
    return ordered[0]


def _is_state_dict_object(component: Any) -> bool:
    # TorchRL's own adapter inference: dump/load objects keep their adapter.
    has = [callable(getattr(component, n, None)) for n in ("dump", "load", "state_dict")]
    return (
        not (has[0] and has[1]) and has[2] and callable(getattr(component, "load_state_dict", None))
    )


class _DirectoryFiles:
    """Files of a component folder, by relative posix path."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def names(self) -> list[str]:
        return sorted(
            p.relative_to(self.root).as_posix() for p in self.root.rglob("*") if p.is_file()
        )

    def size(self, name: str) -> int:
        return (self.root / name).stat().st_size

    def read_text(self, name: str) -> str:
        return (self.root / name).read_text()

    def sha256(self, name: str) -> str:
        return file_sha256(self.root / name)


class _ArchiveFiles:
    """Files of a component inside a checkpoint archive, by path relative to the component."""

    def __init__(self, archive: zipfile.ZipFile, root: str) -> None:
        self.archive, self.prefix = archive, root.rstrip("/") + "/"

    def names(self) -> list[str]:
        n = len(self.prefix)
        members = self.archive.namelist()
        return sorted(m[n:] for m in members if m.startswith(self.prefix) and not m.endswith("/"))

    def size(self, name: str) -> int:
        return self.archive.getinfo(self.prefix + name).file_size

    def read_text(self, name: str) -> str:
        return self.archive.read(self.prefix + name).decode()

    def sha256(self, name: str) -> str:
        with self.archive.open(self.prefix + name) as file:
            return stream_sha256(file)


def _verify_component(files: _DirectoryFiles | _ArchiveFiles, where: str) -> None:
    names = set(files.names())
    if INTEGRITY_FILE in names:
        record = _json(files.read_text, INTEGRITY_FILE, where).get("files")
        if not isinstance(record, dict):
            raise CorruptCheckpointError(f"{where}/{INTEGRITY_FILE} has no 'files' record")
        for name, expected in record.items():
            if name not in names:
                raise CorruptCheckpointError(f"{where}/{name} is missing")
            size = files.size(name)
            if size != expected.get("bytes"):
                raise CorruptCheckpointError(
                    f"{where}/{name} has {size} bytes, the integrity record says "
                    f"{expected.get('bytes')}: the file is truncated or corrupt"
                )
            if files.sha256(name) != expected.get("sha256"):
                raise CorruptCheckpointError(
                    f"{where}/{name} does not match its SHA-256 in {INTEGRITY_FILE}: corrupt"
                )
    for meta in (n for n in names if n.rsplit("/", 1)[-1] == _TENSORDICT_META):
        folder = meta[: -len(_TENSORDICT_META)]
        for key, size in _tensor_sizes(_json(files.read_text, meta, where), f"{where}/{meta}"):
            name = f"{folder}{key}.memmap"
            actual = files.size(name) if name in names else None
            if actual != size and not (actual is None and size == 0):
                raise CorruptCheckpointError(
                    f"{where}/{name} has {actual} bytes, {where}/{meta} describes {size}: the "
                    "tensor file is truncated, missing or corrupt"
                )


def _tensor_sizes(meta: Mapping[str, Any], where: str) -> Iterator[tuple[str, int]]:
    """``(key, bytes)`` of every tensor a TensorDict ``meta.json`` describes."""
    for key, entry in meta.items():
        if not (isinstance(entry, dict) and "shape" in entry and "dtype" in entry):
            continue
        dtype = getattr(torch, str(entry["dtype"]).removeprefix("torch."), None)
        if not isinstance(dtype, torch.dtype):
            raise CorruptCheckpointError(
                f"{where}: key {key!r} has unknown dtype {entry['dtype']!r}"
            )
        numel = 1
        for n in entry["shape"]:
            numel *= int(n)
        yield key, numel * dtype.itemsize


def _json(read_text: Callable[[str], str], name: str, where: str) -> dict[str, Any]:
    try:
        value = json.loads(read_text(name))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise CorruptCheckpointError(f"{where}/{name} is not valid JSON: {error}") from error
    if not isinstance(value, dict):
        raise CorruptCheckpointError(f"{where}/{name} is not a JSON object")
    return value
