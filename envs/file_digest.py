"""SHA-256 digests of files, for the integrity records of datasets and checkpoints."""

from __future__ import annotations

import hashlib
import os
from typing import BinaryIO


def stream_sha256(file: BinaryIO) -> str:
    """Hex SHA-256 of the rest of a binary file object, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    for block in iter(lambda: file.read(1 << 20), b""):
        digest.update(block)
    return digest.hexdigest()


def file_sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes."""
    with open(path, "rb") as file:
        return stream_sha256(file)
