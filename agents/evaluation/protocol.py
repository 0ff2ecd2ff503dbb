"""The paper's protocol: checkpoint selection, mean ± std over seeds, relative improvement.

Aggregation order (style-and-metrics B.7): episode → checkpoint (mean over its test episodes, NaN
metrics excluded and counted) → checkpoint-selection rule within one training seed (mean over the
selected checkpoints) → training seeds (mean ± std). Every metric of a training seed is computed on
the SAME selected checkpoints, chosen by test score.

Selection rules:

* ``"top_k"`` (**headline**): the ``k`` (default 5) checkpoints with the highest test score.
* ``"max"``: the single checkpoint with the highest test score.
* ``"last"``: the checkpoint with the largest ``checkpoint_step``.

Ties in test score go to the later checkpoint.

Besides :data:`METRICS`, a task that declares ``success_levels`` (``TaskSpec``) has one metric
per level ``k``, ``succ_<k>`` (label ``Succ-<k>``, %): the share of its episodes with at least
``k`` stages completed, aggregated like success.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from kan_policy.agents.evaluation.records import EpisodeRecord
from kan_policy.agents.variants import comparison_pairs, table_variants, variant_label
from kan_policy.envs.task_registry import get_task, registered_tasks

SelectionRule = Literal["top_k", "max", "last"]
SELECTION_RULES: tuple[str, ...] = ("top_k", "max", "last")
HEADLINE_RULE: SelectionRule = "top_k"
# Table I's rows and its KAN-vs-baseline pairs, from the variant table.
TABLE_METHODS: tuple[str, ...] = tuple(variant_label(v) for v in table_variants("I"))
TABLE_PAIRS: tuple[tuple[str, str], ...] = tuple(comparison_pairs(table_variants("I")))
TABLE_METRICS: tuple[str, ...] = ("success", "execution_time", "curvature", "dsj")


@dataclass(frozen=True)
class MetricSpec:
    """How one per-episode metric is read, labelled and compared.

    Attributes:
        name: Metric key.
        label: Column label.
        higher_is_better: Direction used by the relative improvement.
        unit: Unit template; ``{L}`` stands for the task's length unit.
    """

    name: str
    label: str
    higher_is_better: bool
    unit: str

    def unit_for(self, length_unit: str) -> str:
        """The unit with the task's length unit filled in."""
        return self.unit.replace("{L}", length_unit)


METRICS: dict[str, MetricSpec] = {
    spec.name: spec
    for spec in (
        MetricSpec("success", "Success", True, "%"),
        MetricSpec("score", "Score", True, "1"),
        MetricSpec("execution_time", "Time", False, "s"),
        MetricSpec("execution_time_success", "Time (successes)", False, "s"),
        MetricSpec("curvature", "Cur", False, "1/{L}"),
        MetricSpec("curvature_gated", "Cur (gated)", False, "1/{L}"),
        MetricSpec("curvature_arc_weighted", "Cur (arc-weighted)", False, "1/{L}"),
        MetricSpec("dsj", "DSJ", False, "1"),
        MetricSpec("log10_dsj", "log10 DSJ", False, "1"),
        MetricSpec("inference_latency_ms", "Latency", False, "ms"),
    )
}


_LEVEL_PREFIX = "succ_"  # level k's metric is "succ_<k>", labelled "Succ-<k>"


def level_metric(k: int) -> str:
    """Name of the metric "share of episodes with at least ``k`` stages completed", %."""
    return f"{_LEVEL_PREFIX}{k}"


def _level_of(metric: str) -> int | None:
    """``k`` of a level metric's name; ``None`` for another name."""
    digits = metric.removeprefix(_LEVEL_PREFIX)
    is_level = digits != metric and digits.isascii() and digits.isdigit()
    return int(digits) if is_level and not digits.startswith("0") else None


def task_level_metrics(task: str) -> tuple[str, ...]:
    """The level metrics of a task's ``success_levels`` (``()``: none, or not a registered id)."""
    if task not in registered_tasks():
        return ()
    return tuple(level_metric(k) for k in get_task(task).success_levels)


def with_level_metrics(
    metrics: Sequence[str], tasks: Iterable[str], after: str = "success"
) -> tuple[str, ...]:
    """``metrics`` with the tasks' level metrics inserted after ``after`` (or appended).

    Args:
        metrics: Metric names, e.g. :data:`TABLE_METRICS`.
        tasks: Task names (registered env ids) of the records reported.
        after: The metric the level metrics follow.

    Returns:
        The names, unchanged when no task declares levels.
    """
    levels = sorted(
        {m for task in tasks for m in task_level_metrics(task)},
        key=_level_of,
    )
    metrics = [m for m in metrics if m not in levels]
    at = metrics.index(after) + 1 if after in metrics else len(metrics)
    return (*metrics[:at], *levels, *metrics[at:])


def _episode_values(records: Sequence[EpisodeRecord], metric: str) -> np.ndarray:
    k = _level_of(metric)
    if k is not None:  # episodes of a task without a stage count: undefined
        counts = [r.stages_completed for r in records]
        return np.array([math.nan if c is None else 100.0 * (c >= k) for c in counts])
    if metric == "success":
        return np.array([100.0 * r.success for r in records])
    if metric == "execution_time_success":
        return np.array([r.execution_time if r.success else math.nan for r in records])
    if metric == "log10_dsj":
        return np.array([r.log10_dsj for r in records])
    return np.array([getattr(r, metric) for r in records], dtype=np.float64)


def metric_spec(metric: str) -> MetricSpec:
    """How ``metric`` (one of :data:`METRICS` or a level metric ``succ_<k>``) is reported.

    Raises:
        ValueError: Another name (the message lists the valid ones).
    """
    k = _level_of(metric)
    if k is not None:
        return MetricSpec(metric, f"Succ-{k}", True, "%")
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {tuple(METRICS)} or succ_<k>, got {metric!r}")
    return METRICS[metric]


# ----------------------------------------------------------------------------------------------
# Checkpoints
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CheckpointSummary:
    """Episode means of every metric for one checkpoint.

    Attributes:
        task: Task name.
        variant: Method name.
        training_seed: Training-run seed.
        checkpoint_id: Checkpoint name.
        checkpoint_step: Training step of the checkpoint.
        length_unit: Length unit of the task.
        seeds: Sorted env seeds of the episodes.
        values: Metric (:data:`METRICS`, then the task's level metrics) → mean over episodes
            with a defined value (``NaN`` if none).
        n_nan: Metric → number of episodes whose value was ``NaN``.
        n_success: Number of successful episodes (denominator of the successes-only means).
    """

    task: str
    variant: str
    training_seed: int
    checkpoint_id: str
    checkpoint_step: int
    length_unit: str
    seeds: tuple[int, ...]
    values: Mapping[str, float]
    n_nan: Mapping[str, int]
    n_success: int

    @property
    def n_episodes(self) -> int:
        """Number of test episodes."""
        return len(self.seeds)


def summarise_checkpoints(records: Sequence[EpisodeRecord]) -> list[CheckpointSummary]:
    """Group records by checkpoint and average every metric over the episodes.

    Args:
        records: Episode records of any number of tasks, variants, seeds and checkpoints.

    Returns:
        One summary per ``(task, variant, training_seed, checkpoint_id)``, sorted by those keys.

    Raises:
        ValueError: On an empty input, a duplicated episode seed within a checkpoint, or a
            checkpoint whose records disagree on ``checkpoint_step`` or ``length_unit``.
    """
    if len(records) == 0:
        raise ValueError("records must not be empty")
    groups: dict[tuple, list[EpisodeRecord]] = defaultdict(list)
    for index, record in enumerate(records):
        if not isinstance(record, EpisodeRecord):
            raise TypeError(
                f"records[{index}] must be an EpisodeRecord, got {type(record).__name__}"
            )
        key = (record.task, record.variant, record.training_seed, record.checkpoint_id)
        groups[key].append(record)
    summaries = []
    for key in sorted(groups):
        group = groups[key]
        name = "/".join(str(part) for part in key)
        for attribute in ("checkpoint_step", "length_unit"):
            found = {getattr(r, attribute) for r in group}
            if len(found) > 1:
                raise ValueError(
                    f"checkpoint {name} has records with different {attribute}: {found}"
                )
        seeds = [r.seed for r in group]
        if len(set(seeds)) != len(seeds):
            duplicated = sorted({s for s in seeds if seeds.count(s) > 1})
            raise ValueError(f"checkpoint {name} has duplicated episode seeds {duplicated}")
        values, n_nan = {}, {}
        for metric in (*METRICS, *task_level_metrics(key[0])):
            episode_values = _episode_values(group, metric)
            defined = episode_values[~np.isnan(episode_values)]
            values[metric] = float(defined.mean()) if defined.size else math.nan
            # Failures have no successes-only time by definition: not counted as undefined.
            undefined = 0 if metric == "execution_time_success" else np.isnan(episode_values).sum()
            n_nan[metric] = int(undefined)
        summaries.append(
            CheckpointSummary(
                task=key[0],
                variant=key[1],
                training_seed=key[2],
                checkpoint_id=key[3],
                checkpoint_step=group[0].checkpoint_step,
                length_unit=group[0].length_unit,
                seeds=tuple(sorted(seeds)),
                values=values,
                n_nan=n_nan,
                n_success=sum(r.success for r in group),
            )
        )
    return summaries


def select_checkpoints(
    summaries: Sequence[CheckpointSummary],
    rule: SelectionRule = HEADLINE_RULE,
    *,
    k: int = 5,
    selection_metric: str = "score",
) -> list[CheckpointSummary]:
    """Pick the checkpoints of ONE training run that a selection rule keeps.

    Args:
        summaries: Checkpoints of one ``(task, variant, training_seed)``.
        rule: ``"top_k"``, ``"max"`` or ``"last"``.
        k: Number of checkpoints for ``"top_k"`` (all are kept when fewer exist).
        selection_metric: Higher-is-better metric that ranks checkpoints (default DP's test score).

    Returns:
        The selected checkpoints, best first (``"last"``: the single latest).
    """
    if rule not in SELECTION_RULES:
        raise ValueError(f"rule must be one of {SELECTION_RULES}, got {rule!r}")
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ValueError(f"k must be a positive int, got {k!r}")
    if not metric_spec(selection_metric).higher_is_better:
        raise ValueError(f"selection_metric must be higher-is-better, got {selection_metric!r}")
    if len(summaries) == 0:
        raise ValueError("summaries must not be empty")
    runs = {(s.task, s.variant, s.training_seed) for s in summaries}
    if len(runs) != 1:
        raise ValueError(f"summaries must come from one training run, got {sorted(runs)}")
    if rule == "last":
        return [max(summaries, key=lambda s: s.checkpoint_step)]

    def rank(summary: CheckpointSummary) -> tuple[float, int]:
        score = summary.values[selection_metric]
        return (-math.inf if math.isnan(score) else score, summary.checkpoint_step)

    ranked = sorted(summaries, key=rank, reverse=True)
    return ranked[: 1 if rule == "max" else k]


# ----------------------------------------------------------------------------------------------
# Across training seeds
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MetricStats:
    """Mean ± std over training seeds of one metric.

    Attributes:
        mean: Mean of the per-seed values (seeds with an undefined value are left out).
        std: Standard deviation of the per-seed values (``ddof`` as requested; ``NaN`` if too few).
        unit: Unit of ``mean`` and ``std``.
        per_seed: Training seed → value (mean over the selected checkpoints).
        n_nan: Episodes of the selected checkpoints whose value was ``NaN`` (excluded).
    """

    mean: float
    std: float
    unit: str
    per_seed: Mapping[int, float]
    n_nan: int

    @property
    def n_seeds(self) -> int:
        """Number of training seeds with a defined value."""
        return sum(not math.isnan(v) for v in self.per_seed.values())


@dataclass(frozen=True)
class ProtocolResult:
    """Aggregated metrics of one method on one task under one selection rule.

    Attributes:
        task: Task name.
        variant: Method name.
        rule: Selection rule (``"top_k"`` is the headline).
        k: ``k`` of the top-k rule.
        length_unit: Length unit of the task.
        metrics: Metric → statistics over training seeds.
        selected: Training seed → ids of the selected checkpoints, best first.
        n_episodes_per_checkpoint: Test episodes per checkpoint.
    """

    task: str
    variant: str
    rule: str
    k: int
    length_unit: str
    metrics: Mapping[str, MetricStats]
    selected: Mapping[int, tuple[str, ...]]
    n_episodes_per_checkpoint: int

    @property
    def n_training_seeds(self) -> int:
        """Number of training seeds aggregated."""
        return len(self.selected)


def evaluate_protocol(
    records: Sequence[EpisodeRecord],
    rule: SelectionRule = HEADLINE_RULE,
    *,
    k: int = 5,
    selection_metric: str = "score",
    ddof: int = 0,
) -> dict[tuple[str, str], ProtocolResult]:
    """Apply the paper's protocol to the records of every ``(task, variant)``.

    For each training seed, select checkpoints by ``selection_metric`` and average each metric over
    those same checkpoints; then take mean ± std over training seeds.

    Args:
        records: Episode records (several checkpoints per training seed, several seeds).
        rule: Selection rule; ``"top_k"`` is the headline.
        k: Checkpoints kept by ``"top_k"``.
        selection_metric: Metric that ranks checkpoints (``"score"`` = DP's test mean score).
        ddof: Delta degrees of freedom of the std over seeds (0 = population std, as numpy).

    Returns:
        ``(task, variant)`` → result.

    Raises:
        ValueError: If checkpoints of one ``(task, variant)`` were evaluated on different episode
            seeds (the comparison would not use the same test set).
    """
    if isinstance(ddof, bool) or not isinstance(ddof, int) or ddof < 0:
        raise ValueError(f"ddof must be a non-negative int, got {ddof!r}")
    runs: dict[tuple[str, str], dict[int, list[CheckpointSummary]]] = defaultdict(
        lambda: defaultdict(list)
    )
    for summary in summarise_checkpoints(records):
        runs[(summary.task, summary.variant)][summary.training_seed].append(summary)
    results = {}
    for (task, variant), by_seed in runs.items():
        checkpoints = [s for seed_summaries in by_seed.values() for s in seed_summaries]
        seed_sets = {s.seeds for s in checkpoints}
        if len(seed_sets) != 1:
            raise ValueError(
                f"{task}/{variant}: checkpoints were evaluated on different episode seeds; "
                "evaluate every checkpoint on the same test seeds"
            )
        units = {s.length_unit for s in checkpoints}
        if len(units) != 1:
            raise ValueError(f"{task}/{variant}: mixed length units {sorted(units)}")
        length_unit = units.pop()
        selected = {
            seed: select_checkpoints(by_seed[seed], rule, k=k, selection_metric=selection_metric)
            for seed in sorted(by_seed)
        }
        metrics = {}
        for metric in checkpoints[0].values:
            spec = metric_spec(metric)
            per_seed = {}
            for seed, chosen in selected.items():
                values = np.array([c.values[metric] for c in chosen])
                defined = values[~np.isnan(values)]
                per_seed[seed] = float(defined.mean()) if defined.size else math.nan
            metrics[metric] = _seed_statistics(
                per_seed,
                spec.unit_for(length_unit),
                n_nan=sum(c.n_nan[metric] for chosen in selected.values() for c in chosen),
                ddof=ddof,
            )
        results[(task, variant)] = ProtocolResult(
            task=task,
            variant=variant,
            rule=rule,
            k=k,
            length_unit=length_unit,
            metrics=metrics,
            selected={
                seed: tuple(c.checkpoint_id for c in chosen) for seed, chosen in selected.items()
            },
            n_episodes_per_checkpoint=len(next(iter(seed_sets))),
        )
    return results


def _seed_statistics(per_seed: dict[int, float], unit: str, n_nan: int, ddof: int) -> MetricStats:
    values = np.array([v for v in per_seed.values() if not math.isnan(v)])
    mean = float(values.mean()) if values.size else math.nan
    std = float(values.std(ddof=ddof)) if values.size > ddof else math.nan
    return MetricStats(mean=mean, std=std, unit=unit, per_seed=per_seed, n_nan=n_nan)


# ----------------------------------------------------------------------------------------------
# Relative improvement
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RelativeImprovement:
    """The paper's average relative improvement of one metric over tasks, in percent.

    ``RI = mean_i (-1)^op (K_i - D_i) / D_i * 100`` with ``op = 0`` when higher is better; a
    positive value always means the KAN policy is better.

    Attributes:
        metric: Metric name.
        percent: Mean over the included tasks (``NaN`` if none).
        per_task: Included task → its relative improvement in percent.
        excluded: Tasks left out because the baseline is 0 or a value is undefined.
    """

    metric: str
    percent: float
    per_task: Mapping[str, float]
    excluded: tuple[str, ...]


def relative_improvement(
    kan: Mapping[str, float],
    baseline: Mapping[str, float],
    *,
    higher_is_better: bool,
    metric: str = "",
) -> RelativeImprovement:
    """Average relative improvement of ``kan`` over ``baseline`` across tasks.

    Args:
        kan: Task → KAN-policy value.
        baseline: Task → baseline value (same tasks).
        higher_is_better: Metric direction (success: True; time, Cur, DSJ: False).
        metric: Metric name stored in the result.

    Returns:
        The improvement; tasks with a zero or undefined baseline (or undefined KAN value) are
        excluded and listed.
    """
    if not isinstance(higher_is_better, bool):
        raise TypeError(f"higher_is_better must be a bool, got {higher_is_better!r}")
    if set(kan) != set(baseline):
        raise ValueError(
            f"kan and baseline must cover the same tasks, got {sorted(kan)} and {sorted(baseline)}"
        )
    sign = 1.0 if higher_is_better else -1.0
    per_task, excluded = {}, []
    for task in sorted(kan):
        k_value, d_value = float(kan[task]), float(baseline[task])
        if d_value == 0 or math.isnan(d_value) or math.isnan(k_value):
            excluded.append(task)
            continue
        per_task[task] = sign * (k_value - d_value) / d_value * 100.0
    percent = float(np.mean(list(per_task.values()))) if per_task else math.nan
    return RelativeImprovement(metric, percent, per_task, tuple(excluded))


def protocol_relative_improvements(
    results: Mapping[tuple[str, str], ProtocolResult],
    kan_variant: str,
    baseline_variant: str,
    metrics: Sequence[str] = TABLE_METRICS,
) -> dict[str, RelativeImprovement]:
    """Relative improvements of one variant over another, over the tasks both were evaluated on.

    Args:
        results: Output of :func:`evaluate_protocol` (one selection rule).
        kan_variant: E.g. ``"KP-C"``.
        baseline_variant: E.g. ``"DP-C"``.
        metrics: Metrics to compare.

    Returns:
        Metric → improvement (computed on the across-seed means).
    """
    tasks = sorted(
        {t for t, v in results if v == kan_variant}
        & {t for t, v in results if v == baseline_variant}
    )
    if not tasks:
        raise ValueError(f"no task has results for both {kan_variant!r} and {baseline_variant!r}")
    improvements = {}
    for metric in metrics:
        spec = metric_spec(metric)
        improvements[metric] = relative_improvement(
            {t: _mean(results[(t, kan_variant)], metric) for t in tasks},
            {t: _mean(results[(t, baseline_variant)], metric) for t in tasks},
            higher_is_better=spec.higher_is_better,
            metric=metric,
        )
    return improvements


# ----------------------------------------------------------------------------------------------
# Table I
# ----------------------------------------------------------------------------------------------


def format_number(value: float) -> str:
    """Three significant digits; scientific notation for very large or small magnitudes."""
    if math.isnan(value):
        return "n/a"
    if value != 0 and not 1e-3 <= abs(value) < 1e4:
        return f"{value:.2e}"
    return f"{value:.3g}"


def _format_percent(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{value:+.1f} %"


def render_table_markdown(
    results: Mapping[tuple[str, str], ProtocolResult],
    *,
    methods: Sequence[str] = TABLE_METHODS,
    pairs: Sequence[tuple[str, str]] = TABLE_PAIRS,
    metrics: Sequence[str] = TABLE_METRICS,
    paper: Mapping[tuple[str, str], Mapping[str, float]] | None = None,
) -> str:
    """Render results as a markdown table laid out like the paper's Table I.

    Rows per task: one per method (mean ± std over training seeds), then one per pair with the
    per-task relative improvement; after all tasks, the average relative improvement of each pair.
    A positive improvement means the first method of the pair is better.

    Args:
        results: Output of :func:`evaluate_protocol` for one selection rule.
        methods: Row order of the methods; missing ``(task, method)`` cells show ``—``.
        pairs: ``(kan, baseline)`` pairs for the relative-improvement rows.
        metrics: Metric columns.
        paper: Optional ``(task, method)`` → metric → value reported by the paper, rendered as an
            extra column block (its relative improvements are computed the same way; values not
            reported show ``—``).

    Returns:
        Markdown text: a one-line description of the protocol, then the table.
    """
    if not results:
        raise ValueError("results must not be empty")
    specs = [metric_spec(metric) for metric in metrics]
    rules = {(r.rule, r.k) for r in results.values()}
    if len(rules) != 1:
        raise ValueError(f"results must share one selection rule, got {sorted(rules)}")
    tasks = sorted({task for task, _ in results})
    header = ["Task", "Method"]
    for spec in specs:
        units = {r.metrics[spec.name].unit for r in results.values() if spec.name in r.metrics}
        suffix = f" ({units.pop()})" if len(units) == 1 else ""
        header.append(f"{spec.label}{suffix} {'↑' if spec.higher_is_better else '↓'}")
    if paper is not None:
        header += [f"Paper {spec.label}" for spec in specs]
    rows = [header, ["---"] * len(header)]

    def paper_value(task: str, method: str, metric: str) -> float:
        return float((paper or {}).get((task, method), {}).get(metric, math.nan))

    for task in tasks:
        for method in methods:
            result = results.get((task, method))
            row = [task, method]
            for spec in specs:
                if result is None or spec.name not in result.metrics:
                    row.append("—")
                else:
                    stats = result.metrics[spec.name]
                    row.append(f"{format_number(stats.mean)} ± {format_number(stats.std)}")
            if paper is not None:
                reported = [paper_value(task, method, s.name) for s in specs]
                row += ["—" if math.isnan(v) else format_number(v) for v in reported]
            rows.append(row)
        for kan_variant, baseline_variant in pairs:
            row = [task, f"{kan_variant} vs {baseline_variant}"]
            for spec in specs:
                row.append(
                    _format_percent(_pair_ri(results, task, kan_variant, baseline_variant, spec))
                )
            if paper is not None:
                for spec in specs:
                    ri = relative_improvement(
                        {task: paper_value(task, kan_variant, spec.name)},
                        {task: paper_value(task, baseline_variant, spec.name)},
                        higher_is_better=spec.higher_is_better,
                    )
                    row.append(_format_percent(ri.percent))
            rows.append(row)
    notes = []
    for kan_variant, baseline_variant in pairs:
        row = ["all tasks", f"average RI {kan_variant} vs {baseline_variant}"]
        try:
            averages = protocol_relative_improvements(
                results, kan_variant, baseline_variant, metrics
            )
        except ValueError:
            averages = {}
        for spec in specs:
            average = averages.get(spec.name)
            row.append(_format_percent(math.nan if average is None else average.percent))
            if average is not None and average.excluded:
                notes.append(
                    f"{spec.label}, {kan_variant} vs {baseline_variant}: excluded tasks "
                    f"{', '.join(average.excluded)} (zero or undefined baseline)."
                )
        if paper is not None:
            row += [""] * len(specs)
        rows.append(row)
    rule, k = rules.pop()
    n_seeds = _count_range({r.n_training_seeds for r in results.values()})
    n_episodes = _count_range({r.n_episodes_per_checkpoint for r in results.values()})
    selection = f"mean of the top-{k} checkpoints by test score" if rule == "top_k" else rule
    caption = (
        f"Checkpoint selection: {selection} per training seed; mean ± std over {n_seeds} training "
        f"seeds; {n_episodes} test episodes per checkpoint. RI > 0 means the first method is "
        "better; n/a = undefined (zero baseline or no defined value)."
    )
    lines = ["| " + " | ".join(row) + " |" for row in rows]
    footnotes = "".join(f"\n- {note}" for note in notes)
    return caption + "\n\n" + "\n".join(lines) + "\n" + (footnotes + "\n" if notes else "")


def _count_range(counts: set[int]) -> str:
    low, high = min(counts), max(counts)
    return str(low) if low == high else f"{low}-{high}"


def _pair_ri(
    results: Mapping[tuple[str, str], ProtocolResult],
    task: str,
    kan_variant: str,
    baseline_variant: str,
    spec: MetricSpec,
) -> float:
    kan, baseline = results.get((task, kan_variant)), results.get((task, baseline_variant))
    if kan is None or baseline is None:
        return math.nan
    return relative_improvement(
        {task: _mean(kan, spec.name)},
        {task: _mean(baseline, spec.name)},
        higher_is_better=spec.higher_is_better,
    ).percent


def _mean(result: ProtocolResult, metric: str) -> float:
    """Across-seed mean of ``metric`` (``NaN`` where the result has none: another task's level)."""
    stats = result.metrics.get(metric)
    return math.nan if stats is None else stats.mean
