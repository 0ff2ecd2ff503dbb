"""Writing a task's ``kp:`` datasets in public file formats (``kan-policy export``).

Each task names its exporters in :attr:`DemoSource.exporters`; this module only finds the
dataset, checks the request and calls the task's exporter, so no format is named here.
"""

from __future__ import annotations

import os
from pathlib import Path

from kan_policy.envs.dataset_catalog import (
    EXPERT_SOURCE,
    dataset_name,
    default_dataset_root,
    scripted_sources,
)
from kan_policy.envs.demo_collection import collect_demos_command
from kan_policy.envs.task_registry import get_task, registered_tasks, resolve


def export_formats(env_id: str) -> tuple[str, ...]:
    """The public formats a task's datasets can be exported to (possibly none)."""
    return tuple(get_task(env_id).demos.exporters)


def export_dataset(
    env_id: str,
    out: str | os.PathLike,
    *,
    file_format: str | None = None,
    source: str = EXPERT_SOURCE,
    root: str | os.PathLike | None = None,
    overwrite: bool = False,
) -> Path:
    """Write the dataset ``root/<dataset_name(env_id, source)>`` as ``file_format``.

    Args:
        env_id: A registered task id.
        out: The file to write.
        file_format: One of :func:`export_formats` (``None``: the task's only one).
        source: The dataset's source (``"expert"``, another scripted source such as ``"mh"``,
            or one of the task's importers).
        root: Dataset root (``None``: :func:`default_dataset_root`).
        overwrite: Replace an existing ``out``.

    Returns:
        ``out`` as the exporter wrote it.

    Raises:
        ValueError: Unknown task, source or format, a task without exporters, a missing
            dataset, or (from the exporter) an existing ``out`` without ``overwrite``.
    """
    formats = export_formats(env_id)
    if not formats:
        raise ValueError(f"{env_id} has no exporters (tasks with one: {_tasks_with_exporters()})")
    if file_format is None:
        if len(formats) > 1:
            raise ValueError(f"{env_id} exports to {formats}: choose one")
        file_format = formats[0]
    if file_format not in formats:
        raise ValueError(f"{env_id} exports to {formats}, not {file_format!r}")
    dataset = Path(root if root is not None else default_dataset_root()) / dataset_name(
        env_id, source
    )
    if not dataset.is_dir():
        if source not in scripted_sources(env_id):
            raise ValueError(f"no dataset at {dataset}: {get_task(env_id).demos.importers[source]}")
        command = collect_demos_command(env_id, None, None, source=source)
        raise ValueError(f"no dataset at {dataset}: collect it first ({command})")
    exporter = resolve(get_task(env_id).demos.exporters[file_format])
    return Path(exporter(dataset, out, overwrite=overwrite))


def _tasks_with_exporters() -> list[str]:
    return [env_id for env_id in registered_tasks() if export_formats(env_id)]
