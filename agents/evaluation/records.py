"""Per-episode evaluation records and their JSON (full) / CSV (scalars only) files.

A record holds everything needed to re-aggregate an evaluation without rerunning rollouts: the
outcome (success, score, time; the stages completed where the task counts them), the executed
positions and the smoothness metrics computed from them with the settings (``v_ε``, speed gate)
written next to them. A task with several end effectors
(e.g. two arms) stores positions ``(N, E, 2|3)``; its curvature and DSJ fields are the mean over
the E paths (:func:`~kan_policy.agents.evaluation.metrics.combine_path_metrics`), and
``path_metrics`` keeps each path's values (JSON files only; CSV files hold the scalars).
``stages_completed`` is written only where it is set (JSON: the key; CSV: the column, when a
record of the file has it), so files of other tasks, and those written before it, lack it.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from kan_policy.agents.evaluation.metrics import (
    MetricResult,
    TrajectoryMetricSettings,
    combine_path_metrics,
    end_effector_paths,
    execution_time,
    path_trajectory_metrics,
    task_metric_settings,
)
from kan_policy.envs.task_registry import TaskSpec

RECORDS_FORMAT = "kan_policy.episode_records"
RECORDS_VERSION = 1


@dataclass(frozen=True, eq=False)
class EpisodeRecord:
    """Outcome and trajectory metrics of one evaluation episode of one checkpoint.

    Attributes:
        seed: Environment reset seed of the episode (e.g. one of the task's test seeds).
        success: Whether the task was solved (the task's outcome rule).
        score: Per-episode task score in ``[0, 1]`` (the task's outcome rule).
        progress_max: Largest per-step progress in ``[0, 1]`` the task reports (Push-T: goal
            coverage; ``NaN`` for tasks without one).
        steps: Env steps executed until termination (first success or the cap).
        execution_time: ``steps * dt`` in seconds.
        dt: Control period in seconds.
        length_unit: Unit of ``positions`` (``"px"`` or ``"m"``); curvatures in ``1/length_unit``.
        curvature: Mean curvature, eq. (11), with ``gamma = speed_epsilon³``.
        curvature_gated: Mean curvature over samples faster than ``min_speed``.
        curvature_arc_weighted: Arc-length-weighted mean curvature.
        dsj: Dimensionless squared jerk, eq. (12), path-length normalised.
            (With several end effectors, each of these four is the mean over their paths.)
        speed_epsilon: ``v_ε`` in ``length_unit``/s used for the curvatures.
        min_speed: Speed gate in ``length_unit``/s used for ``curvature_gated``.
        smoothing_sigma: Gaussian smoothing (samples) applied before the metrics; ``NaN`` = none.
        inference_latency_ms: Mean wall-clock policy inference time per call, in milliseconds.
        checkpoint_id: Name of the evaluated checkpoint.
        checkpoint_step: Training step (or epoch) of the checkpoint; orders checkpoints for "last".
        training_seed: Seed of the training run that produced the checkpoint.
        variant: Method name, e.g. ``"DP-C"``, ``"KP-C"``, ``"DP-T"``, ``"KP-T"``.
        task: Task name (the registered env id).
        positions: Executed positions ``(N, 2|3)``, or ``(N, E, 2|3)`` for E end effectors, in
            ``length_unit``; ``None`` (CSV files).
        path_metrics: With ``(N, E, 2|3)`` positions, metric name (``curvature``,
            ``curvature_gated``, ``curvature_arc_weighted``, ``dsj``) → its E per-path values;
            ``None`` for one end effector (and in CSV files).
        stages_completed: Stages (e.g. subtasks) the episode completed (the task's outcome
            rule); ``None`` for tasks that count none.
    """

    seed: int
    success: bool
    score: float
    progress_max: float
    steps: int
    execution_time: float
    dt: float
    length_unit: str
    curvature: float
    curvature_gated: float
    curvature_arc_weighted: float
    dsj: float
    speed_epsilon: float
    min_speed: float
    smoothing_sigma: float
    inference_latency_ms: float
    checkpoint_id: str
    checkpoint_step: int
    training_seed: int
    variant: str
    task: str
    positions: np.ndarray | None = None
    path_metrics: Mapping[str, tuple[float, ...]] | None = None
    stages_completed: int | None = None

    def __post_init__(self) -> None:
        for name in ("seed", "steps", "checkpoint_step", "training_seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise TypeError(f"EpisodeRecord.{name} must be an int, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.steps < 0:
            raise ValueError(f"EpisodeRecord.steps must be >= 0, got {self.steps}")
        stages = self.stages_completed
        if stages is not None:
            if isinstance(stages, (bool, np.bool_)) or not isinstance(stages, (int, np.integer)):
                raise TypeError(f"EpisodeRecord.stages_completed must be an int, got {stages!r}")
            if stages < 0:
                raise ValueError(f"EpisodeRecord.stages_completed must be >= 0, got {stages}")
            object.__setattr__(self, "stages_completed", int(stages))
        if not isinstance(self.success, (bool, np.bool_)):
            raise TypeError(f"EpisodeRecord.success must be a bool, got {self.success!r}")
        object.__setattr__(self, "success", bool(self.success))
        for name in _FLOAT_FIELDS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(
                value, (int, float, np.integer, np.floating)
            ):
                raise TypeError(f"EpisodeRecord.{name} must be a real number, got {value!r}")
            value = float(value)
            if math.isinf(value):
                raise ValueError(f"EpisodeRecord.{name} must not be infinite")
            object.__setattr__(self, name, value)
        for name in ("score", "progress_max"):
            value = getattr(self, name)
            if not math.isnan(value) and not 0.0 <= value <= 1.0:
                raise ValueError(f"EpisodeRecord.{name} must be within [0, 1] or NaN, got {value}")
        if not self.dt > 0:
            raise ValueError(f"EpisodeRecord.dt must be > 0, got {self.dt}")
        if not self.execution_time >= 0:
            raise ValueError(
                f"EpisodeRecord.execution_time must be >= 0, got {self.execution_time}"
            )
        for name in ("length_unit", "checkpoint_id", "variant", "task"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value:
                raise TypeError(f"EpisodeRecord.{name} must be a non-empty string, got {value!r}")
        if self.positions is not None:
            positions = np.array(self.positions, dtype=np.float64)
            end_effector_paths(positions)
            positions.setflags(write=False)
            object.__setattr__(self, "positions", positions)
        if self.path_metrics is not None:
            values = {
                str(name): tuple(math.nan if v is None else float(v) for v in per_path)
                for name, per_path in dict(self.path_metrics).items()
            }
            counts = {len(v) for v in values.values()}
            if self.positions is not None and np.ndim(self.positions) == 3:
                counts.add(np.shape(self.positions)[1])
            if len(counts) > 1:
                raise ValueError(
                    "EpisodeRecord.path_metrics must give every metric once per end-effector path"
                )
            object.__setattr__(self, "path_metrics", values)

    @property
    def log10_dsj(self) -> float:
        """``log10(dsj)`` (``NaN`` when DSJ is undefined or not positive)."""
        return math.log10(self.dsj) if self.dsj > 0 else math.nan

    @property
    def metric_settings(self) -> TrajectoryMetricSettings:
        """The settings the stored smoothness metrics were computed with."""
        sigma = None if math.isnan(self.smoothing_sigma) else self.smoothing_sigma
        return TrajectoryMetricSettings(self.length_unit, self.speed_epsilon, self.min_speed, sigma)

    def scalars(self) -> dict[str, float | int | bool | str]:
        """Every field except ``positions`` and ``path_metrics``, plus ``log10_dsj``.

        ``stages_completed`` is left out when it is ``None``.
        """
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        values.pop("positions")
        values.pop("path_metrics")
        if self.stages_completed is None:
            values.pop("stages_completed")
        values["log10_dsj"] = self.log10_dsj
        return values

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, EpisodeRecord):
            return NotImplemented
        mine, theirs = self.scalars(), other.scalars()
        same_scalars = mine.keys() == theirs.keys() and all(
            _same_value(mine[name], theirs[name]) for name in mine
        )
        same_paths = _same_path_metrics(self.path_metrics, other.path_metrics)
        if self.positions is None or other.positions is None:
            return same_scalars and same_paths and self.positions is other.positions
        return same_scalars and same_paths and np.array_equal(self.positions, other.positions)


_FLOAT_FIELDS = (
    "score",
    "progress_max",
    "execution_time",
    "dt",
    "curvature",
    "curvature_gated",
    "curvature_arc_weighted",
    "dsj",
    "speed_epsilon",
    "min_speed",
    "smoothing_sigma",
    "inference_latency_ms",
)
_INT_FIELDS = ("seed", "steps", "checkpoint_step", "training_seed")
#: The optional scalar field: absent from the files of tasks that count no stages.
STAGES_FIELD = "stages_completed"
#: The scalar fields every records file holds.
SCALAR_FIELDS: tuple[str, ...] = tuple(
    f.name
    for f in dataclasses.fields(EpisodeRecord)
    if f.name not in ("positions", "path_metrics", STAGES_FIELD)
)
#: The record fields the trajectory metrics fill (one value; per path in ``path_metrics``).
_METRIC_FIELDS = ("curvature", "curvature_gated", "curvature_arc_weighted", "dsj")


def _same_value(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _same_path_metrics(
    a: Mapping[str, tuple[float, ...]] | None, b: Mapping[str, tuple[float, ...]] | None
) -> bool:
    if a is None or b is None:
        return a is b
    return a.keys() == b.keys() and all(
        len(a[k]) == len(b[k]) and all(map(_same_value, a[k], b[k])) for k in a
    )


def _metric_fields(
    positions: ArrayLike, dt: float, settings: TrajectoryMetricSettings
) -> dict[str, object]:
    """The record's metric fields of positions: the four values and ``path_metrics``."""
    per_path = path_trajectory_metrics(positions, dt, settings)
    metrics: dict[str, MetricResult] = combine_path_metrics(per_path)
    fields: dict[str, object] = {name: metrics[name].value for name in _METRIC_FIELDS}
    several = np.ndim(positions) == 3
    fields["path_metrics"] = (
        {name: tuple(m[name].value for m in per_path) for name in _METRIC_FIELDS}
        if several
        else None
    )
    return fields


def build_episode_record(
    *,
    positions: ArrayLike,
    dt: float,
    steps: int,
    success: bool,
    score: float,
    progress_max: float,
    settings: TrajectoryMetricSettings,
    seed: int,
    inference_latency_ms: float,
    checkpoint_id: str,
    checkpoint_step: int,
    training_seed: int,
    variant: str,
    task: str,
    stages_completed: int | None = None,
) -> EpisodeRecord:
    """Compute the trajectory metrics of one episode and wrap everything in a record.

    Args:
        positions: Executed positions ``(N, 2|3)`` (or ``(N, E, 2|3)``, E end effectors) from
            reset to termination, in ``settings.length_unit``.
        dt: Control period in seconds.
        steps: Env steps until termination (first success or the cap).
        success: Whether the episode succeeded.
        score: Per-episode score in ``[0, 1]``.
        progress_max: Largest per-step progress in ``[0, 1]`` (``NaN`` if the task has none).
        settings: Units, ``v_ε`` and speed gate of the smoothness metrics.
        seed: Env reset seed.
        inference_latency_ms: Mean policy inference time per call, ms.
        checkpoint_id: Checkpoint name.
        checkpoint_step: Training step or epoch of the checkpoint.
        training_seed: Training-run seed.
        variant: Method name (``"KP-C"`` …).
        task: Task name.
        stages_completed: Stages the episode completed (``None``: the task counts none).

    Returns:
        The record, with positions stored.
    """
    return EpisodeRecord(
        seed=seed,
        success=success,
        score=score,
        progress_max=progress_max,
        steps=steps,
        execution_time=execution_time(steps, dt).value,
        dt=dt,
        length_unit=settings.length_unit,
        **_metric_fields(positions, dt, settings),
        speed_epsilon=settings.speed_epsilon,
        min_speed=settings.min_speed,
        smoothing_sigma=_sigma_field(settings),
        inference_latency_ms=inference_latency_ms,
        checkpoint_id=checkpoint_id,
        checkpoint_step=checkpoint_step,
        training_seed=training_seed,
        variant=variant,
        task=task,
        positions=np.asarray(positions, dtype=np.float64),
        stages_completed=stages_completed,
    )


def build_task_episode_record(
    spec: TaskSpec, *, info: Mapping[str, ArrayLike], **fields: object
) -> EpisodeRecord:
    """Record of an episode of a registered task: outcome, ``dt`` and metric settings from it.

    Args:
        spec: The task.
        info: Per-step values ``(T, ...)`` of the task's info fields its outcome rule reads.
        **fields: The remaining keyword arguments of :func:`build_episode_record` (``positions``,
            ``steps``, ``seed``, latency and provenance).

    Returns:
        The record.
    """
    outcome = spec.episode_outcome({k: np.asarray(v) for k, v in info.items()})
    return build_episode_record(
        success=outcome.success,
        score=outcome.score,
        progress_max=outcome.progress_max,
        stages_completed=outcome.stages_completed,
        dt=spec.control_dt,
        settings=task_metric_settings(spec),
        **fields,
    )


def recompute_metrics(
    record: EpisodeRecord, settings: TrajectoryMetricSettings | None = None
) -> EpisodeRecord:
    """Recompute the smoothness metrics of a record from its stored positions.

    Args:
        record: A record with positions (loaded from JSON, not CSV).
        settings: New settings; ``None`` reuses the record's own.

    Returns:
        A copy with curvature, DSJ (and ``path_metrics``), ``speed_epsilon`` and ``min_speed``
        updated.
    """
    if record.positions is None:
        raise ValueError(
            "record has no positions (CSV records are scalars only); load the JSON file"
        )
    settings = record.metric_settings if settings is None else settings
    if settings.length_unit != record.length_unit:
        raise ValueError(
            f"settings.length_unit={settings.length_unit!r} differs from the record's "
            f"{record.length_unit!r}; convert the positions first"
        )
    return dataclasses.replace(
        record,
        **_metric_fields(record.positions, record.dt, settings),
        speed_epsilon=settings.speed_epsilon,
        min_speed=settings.min_speed,
        smoothing_sigma=_sigma_field(settings),
    )


def _sigma_field(settings: TrajectoryMetricSettings) -> float:
    return math.nan if settings.smoothing_sigma is None else settings.smoothing_sigma


# ----------------------------------------------------------------------------------------------
# Files
# ----------------------------------------------------------------------------------------------


def _json_scalar(value: object) -> object:
    # Strict JSON has no NaN: store undefined metrics as null.
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def _record_from_mapping(values: dict, with_positions: bool) -> EpisodeRecord:
    if "coverage_max" in values and "progress_max" not in values:  # written before 2026-12-16
        values = {("progress_max" if k == "coverage_max" else k): v for k, v in values.items()}
    missing = [name for name in SCALAR_FIELDS if name not in values]
    if missing:
        raise ValueError(f"missing fields {missing}")
    kwargs: dict[str, object] = {}
    for name in SCALAR_FIELDS:
        value = values[name]
        if name in _FLOAT_FIELDS:
            kwargs[name] = math.nan if value is None or value == "" else float(value)
        elif name in _INT_FIELDS:
            kwargs[name] = _parse_int(name, value)
        elif name == "success":
            kwargs[name] = _parse_bool(value)
        else:
            kwargs[name] = value
    stages = values.get(STAGES_FIELD)  # absent from files of other tasks and older files
    kwargs[STAGES_FIELD] = (
        None if stages is None or stages == "" else _parse_int(STAGES_FIELD, stages)
    )
    if with_positions:
        positions = values.get("positions")
        kwargs["positions"] = None if positions is None else np.asarray(positions, dtype=np.float64)
        path_metrics = values.get("path_metrics")
        if path_metrics is not None and not isinstance(path_metrics, dict):
            raise ValueError("path_metrics must be an object of per-path value lists")
        kwargs["path_metrics"] = path_metrics
    return EpisodeRecord(**kwargs)


def _parse_int(name: str, value: object) -> int:
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lstrip("-").isdigit():
        return int(value)
    raise ValueError(f"{name} must be an integer, got {value!r}")


def _parse_bool(value: object) -> bool:
    if isinstance(value, bool):
        return value
    if value in ("True", "true", "1"):
        return True
    if value in ("False", "false", "0"):
        return False
    raise ValueError(f"success must be a boolean, got {value!r}")


def _check_records(records: Iterable[EpisodeRecord]) -> list[EpisodeRecord]:
    records = list(records)
    for index, record in enumerate(records):
        if not isinstance(record, EpisodeRecord):
            raise TypeError(
                f"records[{index}] must be an EpisodeRecord, got {type(record).__name__}"
            )
    return records


def _json_path_metrics(record: EpisodeRecord) -> dict[str, object]:
    # Written only for several end effectors: one-path files stay as they were.
    if record.path_metrics is None:
        return {}
    values = {k: [_json_scalar(v) for v in per_path] for k, per_path in record.path_metrics.items()}
    return {"path_metrics": values}


def save_records_json(records: Iterable[EpisodeRecord], path: str | Path) -> Path:
    """Write records, positions included, to a JSON file (undefined metrics stored as ``null``).

    Args:
        records: Records to save.
        path: Output file; parent folders are created.

    Returns:
        The path written.
    """
    records = _check_records(records)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": RECORDS_FORMAT,
        "version": RECORDS_VERSION,
        "records": [
            {
                **{name: _json_scalar(value) for name, value in record.scalars().items()},
                "positions": None if record.positions is None else record.positions.tolist(),
                **_json_path_metrics(record),
            }
            for record in records
        ],
    }
    path.write_text(json.dumps(payload, allow_nan=False))
    return path


def load_records_json(path: str | Path) -> list[EpisodeRecord]:
    """Read records written by :func:`save_records_json`.

    Args:
        path: JSON file.

    Returns:
        The records, positions included.

    Raises:
        FileNotFoundError: If the file does not exist.
        ValueError: If the file is not a valid records file (the message names the file).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"episode records file not found: {path}")
    try:
        payload = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: not a valid JSON records file ({error})") from error
    if not isinstance(payload, dict) or payload.get("format") != RECORDS_FORMAT:
        raise ValueError(f"{path}: not a {RECORDS_FORMAT} file")
    if payload.get("version") != RECORDS_VERSION:
        raise ValueError(f"{path}: unsupported version {payload.get('version')!r}")
    entries = payload.get("records")
    if not isinstance(entries, list):
        raise ValueError(f"{path}: 'records' must be a list")
    records = []
    for index, entry in enumerate(entries):
        where = f"{path}: record {index}"
        if not isinstance(entry, dict):
            raise ValueError(f"{where} is not an object")
        try:
            records.append(_record_from_mapping(entry, with_positions=True))
        except (TypeError, ValueError) as error:
            raise ValueError(f"{where}: {error}") from error
    return records


def save_records_csv(records: Sequence[EpisodeRecord], path: str | Path) -> Path:
    """Write the scalar fields of records (no positions) to a CSV file, one row per episode.

    Args:
        records: Records to save.
        path: Output file; parent folders are created.

    Returns:
        The path written.
    """
    records = _check_records(records)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stages = [STAGES_FIELD] if any(r.stages_completed is not None for r in records) else []
    with path.open("w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=[*SCALAR_FIELDS, *stages, "log10_dsj"])
        writer.writeheader()
        for record in records:
            writer.writerow(
                {k: repr(v) if isinstance(v, float) else v for k, v in record.scalars().items()}
            )
    return path


def load_records_csv(path: str | Path) -> list[EpisodeRecord]:
    """Read records written by :func:`save_records_csv` (positions are ``None``).

    Args:
        path: CSV file.

    Returns:
        The records.

    Raises:
        FileNotFoundError: If the file does not exist.
        ValueError: If a column is missing or a value is invalid (the message names the file).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"episode records file not found: {path}")
    try:
        with path.open(newline="") as file:
            reader = csv.DictReader(file)
            rows = list(reader)
            columns = reader.fieldnames or []
    except (csv.Error, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: not a valid CSV records file ({error})") from error
    missing = [name for name in SCALAR_FIELDS if name not in columns]
    if missing:
        raise ValueError(f"{path}: not a CSV records file, missing columns {missing}")
    records = []
    for index, row in enumerate(rows):
        where = f"{path}: row {index + 2}"
        try:
            records.append(_record_from_mapping(row, with_positions=False))
        except (TypeError, ValueError) as error:
            raise ValueError(f"{where}: {error}") from error
    return records
