"""Evaluate policy snapshots into a results folder that survives interruption.

A results folder holds ``results.json`` (every episode record, positions included),
``results.csv`` (the scalars) and ``evaluation.json`` (a manifest: for each evaluated checkpoint its
file's SHA-256 and the settings that shape its episodes). Records are written after every round of
episodes, so an interrupted evaluation keeps what it finished; evaluating the same checkpoint into
the same folder again runs only the seeds it lacks. Used by ``evaluate.py`` and ``compare.py``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from kan_policy.agents.action_codec_policy import split_action_codec
from kan_policy.agents.chunked_policy import ChunkedPolicy
from kan_policy.agents.evaluation.records import (
    EpisodeRecord,
    load_records_json,
    save_records_csv,
    save_records_json,
)
from kan_policy.agents.evaluation.rollout import EpisodeLabels, evaluate_policy
from kan_policy.agents.policy_checkpoint import load_policy_snapshot
from kan_policy.agents.training.config_schema import check_device
from kan_policy.agents.training.run_setup import make_eval_env_factory
from kan_policy.agents.variants import variant_label
from kan_policy.envs.file_digest import file_sha256
from kan_policy.envs.seeding import check_seed_range
from kan_policy.envs.task_registry import TaskSpec, get_task

MANIFEST_FORMAT = "kan_policy.evaluation_manifest"
MANIFEST_VERSION = 1
RESULTS_FILE = "results.json"
RESULTS_CSV_FILE = "results.csv"
MANIFEST_FILE = "evaluation.json"


def positive_int(text: str) -> int:
    """``argparse`` type: an integer >= 1."""
    return _bounded_int(text, 1)


def non_negative_int(text: str) -> int:
    """``argparse`` type: an integer >= 0."""
    return _bounded_int(text, 0)


def _bounded_int(text: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {value}")
    return value


def device_arg(text: str) -> str:
    """``argparse`` type: a torch device this machine has."""
    try:
        check_device(text, "--device")
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def add_rollout_arguments(parser: argparse.ArgumentParser) -> None:
    """The rollout options shared by ``evaluate.py`` and ``compare.py``."""
    parser.add_argument(
        "--episodes", type=positive_int, default=None, help="test episodes (default: the task's)"
    )
    parser.add_argument(
        "--start-seed",
        type=non_negative_int,
        default=None,
        help="seed of the first episode (default: the task's first test seed)",
    )
    parser.add_argument(
        "--num-envs", type=positive_int, default=25, help="envs stepped together (default: 25)"
    )
    parser.add_argument(
        "--max-steps",
        type=positive_int,
        default=None,
        help="step cap per episode (default: the task's episode cap)",
    )


def add_runtime_arguments(parser: argparse.ArgumentParser) -> None:
    """``--device``, ``--threads`` and ``--no-progress``."""
    parser.add_argument(
        "--device", type=device_arg, default="cpu", help="torch device (default: cpu)"
    )
    parser.add_argument(
        "--threads",
        type=non_negative_int,
        default=0,
        help="torch intra-op threads (default: 0 = torch's default)",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide progress bars")


@dataclass(frozen=True)
class EvaluationSettings:
    """Which episodes to run and how.

    ``None`` for ``start_seed``, ``episodes`` or ``max_steps`` means the task's test seeds and
    episode cap (:meth:`resolved`).

    Attributes:
        start_seed: Seed of the first test episode.
        episodes: Number of test episodes (seeds ``start_seed .. start_seed + episodes - 1``).
        num_envs: Envs stepped together (the policy's batch size).
        max_steps: Step cap of an episode.
        sampling_seed: Seed of the diffusion sampling noise (``None``: global RNG).
        num_inference_steps: Denoising steps; ``None`` keeps the snapshot's own.
        video_episodes: Render the first N episodes (frames returned for MP4 export).
    """

    start_seed: int | None = None
    episodes: int | None = None
    num_envs: int = 25
    max_steps: int | None = None
    sampling_seed: int | None = 0
    num_inference_steps: int | None = None
    video_episodes: int = 0

    def __post_init__(self) -> None:
        minimum = {"start_seed": 0, "episodes": 1, "num_envs": 1, "max_steps": 1}
        minimum |= {"video_episodes": 0}
        for name, low in minimum.items():
            if getattr(self, name) is not None:
                _check_int(name, getattr(self, name), low)
        if self.start_seed is not None:
            check_seed_range(self.start_seed, self.episodes or 1, name="start_seed")
        for name in ("sampling_seed", "num_inference_steps"):
            if getattr(self, name) is not None:
                _check_int(name, getattr(self, name), 0 if name == "sampling_seed" else 1)
        if self.episodes is not None and self.video_episodes > self.episodes:
            raise ValueError(
                f"video_episodes ({self.video_episodes}) must be <= episodes ({self.episodes})"
            )

    def resolved(self, task: TaskSpec) -> EvaluationSettings:
        """These settings with the task's test seeds and episode cap where they are ``None``."""
        defaults = {
            "start_seed": task.test_start_seed,
            "episodes": task.test_episodes,
            "max_steps": task.max_episode_steps,
        }
        return dataclasses.replace(
            self, **{k: v for k, v in defaults.items() if getattr(self, k) is None}
        )

    @property
    def seeds(self) -> range:
        """The test seeds, in order (of resolved settings)."""
        if self.start_seed is None or self.episodes is None:
            raise ValueError("seeds of unresolved settings: call resolved(task) first")
        return range(self.start_seed, self.start_seed + self.episodes)


def _check_int(name: str, value: object, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an int, got {value!r}")
    if value < low:
        raise ValueError(f"{name} must be >= {low}, got {value}")


# ----------------------------------------------------------------------------- snapshots


@dataclass(frozen=True)
class Snapshot:
    """A loaded policy snapshot and the provenance written into its episode records.

    Attributes:
        path: The snapshot file.
        policy: The policy (eval mode), with the requested number of inference steps.
        env_id: The registered task it was trained for.
        labels: Variant, training seed, checkpoint id and step of the records.
        sha256: Hex digest of the file (tells two snapshots with the same name apart).
    """

    path: Path
    policy: ChunkedPolicy
    env_id: str
    labels: EpisodeLabels
    sha256: str

    @property
    def key(self) -> tuple[str, int, str]:
        """``(variant, training_seed, checkpoint_id)``: how records name their checkpoint."""
        return (self.labels.variant, self.labels.training_seed, self.labels.checkpoint_id)

    @property
    def name(self) -> str:
        """A readable name, e.g. ``"KP-C seed 0 step_0006000"``."""
        return f"{self.labels.variant} seed {self.labels.training_seed} {self.labels.checkpoint_id}"


def resolve_snapshot_path(path: str | Path) -> Path:
    """A snapshot file, or a training run folder (then its ``snapshots/last.ckpt``).

    Raises:
        FileNotFoundError: If neither exists.
    """
    path = Path(path)
    if path.is_dir():
        last = path / "snapshots" / "last.ckpt"
        if not last.is_file():
            raise FileNotFoundError(
                f"{path} is a folder without snapshots/last.ckpt; pass a snapshot file or a "
                "training run folder"
            )
        return last
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    return path


def load_snapshot(
    path: str | Path,
    *,
    expected_env_id: str | None = None,
    num_inference_steps: int | None = None,
    checkpoint_id: str | None = None,
    device: str = "cpu",
) -> Snapshot:
    """Load a snapshot for evaluation and check that it fits its env.

    Args:
        path: Snapshot file or training run folder (see :func:`resolve_snapshot_path`).
        expected_env_id: If given, the snapshot must have been trained for this env.
        num_inference_steps: Override of the denoising steps (``None``: the snapshot's).
        checkpoint_id: Name of the checkpoint in the records (default: the file stem, e.g.
            ``"step_0002000"`` or ``"last"``).
        device: Torch device of the policy.

    Returns:
        The snapshot.

    Raises:
        FileNotFoundError: Missing file.
        ValueError: Corrupt file, another env, an env this runner cannot evaluate, observation
            sizes that do not match the env, or a bad ``num_inference_steps``.
    """
    path = resolve_snapshot_path(path)
    policy, metadata = load_policy_snapshot(
        path, expected_env_id=expected_env_id, map_location=device
    )
    env_id = policy.config.env_id
    try:
        task = get_task(env_id)
    except ValueError as err:
        raise ValueError(f"{path} was trained for env {env_id!r}: {err}") from None
    obs_dim, action_dim = task.obs_dim, task.action_dim
    sizes = (policy.config.obs_dim, split_action_codec(policy)[1].env_dim)  # env actions
    if sizes != (obs_dim, action_dim):
        raise ValueError(
            f"{path} has obs/action sizes {sizes} but {env_id} has ({obs_dim}, {action_dim})"
        )
    if num_inference_steps is not None:
        policy.with_sampling_overrides(num_inference_steps=num_inference_steps)
    info = metadata.get("info", {})
    labels = EpisodeLabels(
        checkpoint_id=checkpoint_id or path.stem,
        checkpoint_step=int(info.get("step", 0)),
        training_seed=int(info.get("train_seed", 0)),
        variant=variant_label(policy.config.variant),
        task=env_id,
    )
    return Snapshot(path, policy, env_id, labels, file_sha256(path))


# ----------------------------------------------------------------------------- results folder


class ResultsFolder:
    """The records and manifest of one results folder, rewritten after every round.

    Args:
        directory: The folder (created if missing).

    Raises:
        ValueError: If an existing ``results.json`` or ``evaluation.json`` is corrupt, or they
            disagree (records of a checkpoint the manifest does not know).
    """

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        if self.directory.exists() and not self.directory.is_dir():
            raise ValueError(f"--out {self.directory} exists and is not a folder")
        self.directory.mkdir(parents=True, exist_ok=True)
        self.records: list[EpisodeRecord] = []
        self.checkpoints: dict[str, dict[str, Any]] = {}
        results, manifest = self.results_path, self.directory / MANIFEST_FILE
        if results.exists():
            self.records = load_records_json(results)
        if manifest.exists():
            self.checkpoints = _read_manifest(manifest)
        unknown = {_key_name(_record_key(r)) for r in self.records} - set(self.checkpoints)
        if unknown:
            raise ValueError(
                f"{results} holds records of checkpoints {sorted(unknown)} that {manifest} does "
                "not describe; use another output folder"
            )

    @property
    def results_path(self) -> Path:
        """``results.json`` of the folder."""
        return self.directory / RESULTS_FILE

    def records_of(
        self, snapshot: Snapshot, seeds: Sequence[int] | None = None
    ) -> list[EpisodeRecord]:
        """Records of one snapshot (optionally only these seeds), sorted by seed."""
        wanted = None if seeds is None else set(seeds)
        chosen = [
            r
            for r in self.records
            if _record_key(r) == snapshot.key and (wanted is None or r.seed in wanted)
        ]
        return sorted(chosen, key=lambda r: r.seed)

    def register(self, snapshot: Snapshot, settings: EvaluationSettings) -> set[int]:
        """Declare that ``snapshot`` is evaluated here; returns the seeds it already has.

        Raises:
            ValueError: If the folder holds a different file under the same checkpoint name, or
                episodes of it run with other settings (they would not be comparable).
        """
        entry = {
            "path": str(snapshot.path),
            "sha256": snapshot.sha256,
            "checkpoint_step": snapshot.labels.checkpoint_step,
            "task": snapshot.env_id,
            "max_steps": settings.max_steps,
            "sampling_seed": settings.sampling_seed,
            **snapshot.policy.sampling_settings(),
        }
        name = _key_name(snapshot.key)
        stored = self.checkpoints.get(name)
        if stored is not None:
            if stored["sha256"] != entry["sha256"]:
                raise ValueError(
                    f"{self.directory} holds results of another file named {name} "
                    f"({stored['path']}); use another --out folder or remove it"
                )
            keys = (set(entry) | set(stored)) - {"path"}
            changed = sorted(k for k in keys if stored.get(k) != entry.get(k))
            if changed:
                details = ", ".join(f"{k}: {stored.get(k)!r} -> {entry.get(k)!r}" for k in changed)
                raise ValueError(
                    f"{self.directory} holds episodes of {name} run with other settings "
                    f"({details}); use another --out folder or the same settings"
                )
        self.checkpoints[name] = entry
        self._write_manifest()
        return {r.seed for r in self.records_of(snapshot)}

    def add(self, records: Sequence[EpisodeRecord]) -> None:
        """Append records and rewrite the files (atomically: a crash leaves the old ones)."""
        self.records.extend(records)
        _replace_atomically(self.results_path, lambda tmp: save_records_json(self.records, tmp))
        _replace_atomically(
            self.directory / RESULTS_CSV_FILE, lambda tmp: save_records_csv(self.records, tmp)
        )

    def _write_manifest(self) -> None:
        payload = {
            "format": MANIFEST_FORMAT,
            "version": MANIFEST_VERSION,
            "checkpoints": self.checkpoints,
        }
        _replace_atomically(
            self.directory / MANIFEST_FILE,
            lambda tmp: tmp.write_text(json.dumps(payload, indent=2)),
        )


def _record_key(record: EpisodeRecord) -> tuple[str, int, str]:
    return (record.variant, record.training_seed, record.checkpoint_id)


def _key_name(key: tuple[str, int, str]) -> str:
    variant, seed, checkpoint_id = key
    return f"{variant}/seed{seed}/{checkpoint_id}"


def _read_manifest(path: Path) -> dict[str, dict[str, Any]]:
    try:
        payload = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: not a valid evaluation manifest ({error})") from error
    if not isinstance(payload, dict) or payload.get("format") != MANIFEST_FORMAT:
        raise ValueError(f"{path}: not a {MANIFEST_FORMAT} file")
    if payload.get("version") != MANIFEST_VERSION:
        raise ValueError(f"{path}: unsupported version {payload.get('version')!r}")
    checkpoints = payload.get("checkpoints")
    if not isinstance(checkpoints, dict) or not all(
        isinstance(v, dict) and "sha256" in v for v in checkpoints.values()
    ):
        raise ValueError(f"{path}: 'checkpoints' must map names to entries with a sha256")
    return checkpoints


def _replace_atomically(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    tmp.replace(path)


# ----------------------------------------------------------------------------- evaluation


def evaluate_snapshot(
    snapshot: Snapshot,
    folder: ResultsFolder,
    settings: EvaluationSettings,
    *,
    progress: bool = True,
) -> tuple[list[EpisodeRecord], dict[int, np.ndarray]]:
    """Evaluate a snapshot on the test seeds it has no record of yet in ``folder``.

    Args:
        snapshot: The snapshot.
        folder: Where records are read from (resume) and written after every round.
        settings: Episodes and sampling.
        progress: Show a progress bar (episodes done, running success rate).

    Returns:
        ``(records of all requested seeds sorted by seed, {seed: frames (T, H, W, 3) uint8})``;
        frames exist only for video episodes run now (not for resumed ones).
    """
    settings = settings.resolved(get_task(snapshot.env_id))
    done = folder.register(snapshot, settings)
    todo = [s for s in settings.seeds if s not in done]
    if done.intersection(settings.seeds):
        print(
            f"{snapshot.name}: {len(settings.seeds) - len(todo)} of {settings.episodes} episodes "
            f"already in {folder.results_path}; running {len(todo)}"
        )
    videos: dict[int, np.ndarray] = {}
    if todo:
        _, videos = evaluate_policy(
            snapshot.policy,
            make_eval_env_factory(
                snapshot.env_id, snapshot.policy.config.n_obs_steps, settings.max_steps
            ),
            start_seed=settings.start_seed,
            episodes=settings.episodes,
            num_envs=min(settings.num_envs, len(todo)),
            max_steps=settings.max_steps,
            task=get_task(snapshot.env_id),
            labels=snapshot.labels,
            sampling_seed=settings.sampling_seed,
            skip_seeds=sorted(done),
            on_round=folder.add,
            video_episodes=settings.video_episodes,
            progress=progress,
        )
    return folder.records_of(snapshot, settings.seeds), videos


def set_threads(threads: int) -> None:
    """Limit torch's intra-op threads (``0``: keep torch's default)."""
    if threads:
        torch.set_num_threads(threads)
