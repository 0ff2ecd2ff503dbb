"""The TorchRL replay buffer over a demonstration dataset, for ``load_dataset("kp:<name>")``."""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

from torchrl.data.datasets.common import BaseDatasetExperienceReplay
from torchrl.data.replay_buffers import ImmutableDatasetWriter, TensorStorage

from kan_policy.envs.dataset_catalog import (
    DATASET_PREFIX,
    default_dataset_root,
    parse_dataset_name,
    scripted_sources,
)
from kan_policy.envs.demo_collection import collect_demos, collect_demos_command, expert_policy_spec
from kan_policy.envs.demo_dataset import read_dataset
from kan_policy.envs.task_registry import get_task


class KPDemoExperienceReplay(BaseDatasetExperienceReplay):
    """Replay buffer over a project demonstration dataset, for ``load_dataset("kp:<name>")``.

    Rows have batch size ``[n_steps]`` and the keys listed in :mod:`kan_policy.envs.demo_dataset`;
    samplers such as ``SliceSampler(traj_key="episode")`` or the ``Sequence`` sample unit (which
    reads ``("next", "done")``) give fixed-length windows. The storage is read-only
    (``ImmutableDatasetWriter``).

    Args:
        dataset_id: Dataset name ``"<task dataset_name>_<source>"``.
        batch_size: Default number of elements per ``sample()``.
        root: Folder holding the datasets; default :func:`default_dataset_root`.
        generate: If the dataset is missing and this is True, collect it with its source's
            scripted expert (scripted sources only: ``"expert"``, e.g. ``"mh"``); if False, raise
            ``FileNotFoundError`` with the command to run (or, for an imported source, how to
            import it).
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
        head = f"dataset '{DATASET_PREFIX}:{self.dataset_id}' not found at {self.data_path}."
        try:
            env_id, source = parse_dataset_name(self.dataset_id)
        except ValueError as err:
            return f"{head} {err}"
        if source not in scripted_sources(env_id):
            return f"{head} {get_task(env_id).demos.importers[source]}"
        command = collect_demos_command(env_id, episodes, seed, self.root, source)
        return f"{head} Generate it with:\n  {command}\nor pass generate=True."

    def _warn_if_stale(self) -> None:
        """Warns when a scripted dataset was collected by another version of its expert."""
        env_id, source = self.metadata.get("env_id"), self.metadata.get("source")
        try:
            expert = expert_policy_spec(env_id, source)
        except ValueError:  # imported data, an unregistered env, or a task without that expert
            return
        stored, current = self.metadata.get("expert_version"), expert.version
        if self.metadata.get("expert") == expert.name and stored != current:
            command = collect_demos_command(
                env_id, self.metadata["n_episodes"], self.metadata["seed"], self.root, source
            )
            warnings.warn(
                f"{self.data_path} was collected by expert version {stored!r}; the current "
                f"expert is version {current!r}. Regenerate it with:\n  {command} --overwrite",
                UserWarning,
                stacklevel=3,
            )

    def _generate(self, episodes: int, seed: int, workers: int) -> None:
        env_id, source = parse_dataset_name(self.dataset_id)
        if source not in scripted_sources(env_id):
            raise FileNotFoundError(self._missing_message(episodes, seed))
        collect_demos(env_id, episodes, seed=seed, source=source, root=self.root, workers=workers)
