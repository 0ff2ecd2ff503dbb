"""Report figures: agent paths coloured by local curvature (paper Fig. 1) and metric bar charts.

Figures are drawn on ``matplotlib.figure.Figure`` objects (Agg canvas), never through pyplot, so
they work headless and leave no global state behind.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.collections import LineCollection
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from kan_policy.agents.evaluation.metrics import end_effector_paths, local_curvature
from kan_policy.agents.evaluation.protocol import ProtocolResult, metric_spec
from kan_policy.agents.evaluation.records import EpisodeRecord

GoalOutline = np.ndarray | Callable[[Axes], None]


CURVATURE_COLOUR_MAP = colormaps["viridis"].with_extremes(bad="lightgrey")


def segment_curvatures(record: EpisodeRecord, dims: int = 2) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`segment_curvature` of each end-effector path of a record."""
    return [segment_curvature(record, path, dims) for path in end_effector_paths(record.positions)]


def segment_curvature(
    record: EpisodeRecord, positions: np.ndarray, dims: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Polyline segments of one end-effector path and the local curvature of each segment.

    Args:
        record: The episode (its ``dt``, ``speed_epsilon`` and smoothing set the curvature).
        positions: The path ``(N, 2|3)`` in ``record.length_unit``.
        dims: Leading coordinates kept in the segments (2: the x-y plane); the curvature always
            uses all of them.

    Returns:
        ``(segments, curvature)`` of shapes ``(N-1, 2, dims)`` and ``(N-1,)``, curvature in
        1/length, NaN where undefined.
    """
    sigma = None if math.isnan(record.smoothing_sigma) else record.smoothing_sigma
    curvature, _ = local_curvature(
        positions, record.dt, speed_epsilon=record.speed_epsilon, smoothing_sigma=sigma
    )
    kept = positions[:, :dims]
    segments = np.stack([kept[:-1], kept[1:]], axis=1)
    # Segment i joins samples i and i+1; colour it by interior sample i+1 (the last one repeats).
    if curvature.size == 0:
        return segments, np.full(len(segments), np.nan)
    return segments, np.append(curvature, curvature[-1])[: len(segments)]


def colour_norm(values: list[np.ndarray]) -> LogNorm:
    """Log colour scale over the 2nd-98th percentile of the positive finite ``values``."""
    pooled = np.concatenate(values) if values else np.empty(0)
    positive = pooled[np.isfinite(pooled) & (pooled > 0)]
    if positive.size == 0:
        return LogNorm(vmin=1e-6, vmax=1e-3, clip=True)
    # 2nd-98th percentile: near-stationary samples would otherwise flatten the colour scale.
    low, high = np.percentile(positive, [2, 98])
    if not high > low:
        low, high = low / 10, high * 10
    return LogNorm(vmin=low, vmax=high, clip=True)


def curvature_lines(
    drawn: Mapping[str, Sequence[EpisodeRecord]], dims: int = 2
) -> tuple[dict[str, list[tuple[np.ndarray, np.ndarray]]], LogNorm]:
    """Per method, each path's segments and curvatures (``dims`` coordinates); the shared norm."""
    lines = {
        m: [s for r in records for s in segment_curvatures(r, dims)] for m, records in drawn.items()
    }
    return lines, colour_norm([c for per_method in lines.values() for _, c in per_method])


def curvature_collection(
    collection_type: type[LineCollection],
    segments: np.ndarray,
    curvature: np.ndarray,
    norm: LogNorm,
) -> LineCollection:
    """A line collection of ``segments`` coloured by ``curvature`` (undefined values grey)."""
    collection = collection_type(segments, cmap=CURVATURE_COLOUR_MAP, norm=norm, linewidths=2.0)
    collection.set_array(np.ma.masked_invalid(curvature))
    return collection


def drawn_records(
    records_by_method: Mapping[str, Sequence[EpisodeRecord]], max_episodes: int
) -> tuple[dict[str, list[EpisodeRecord]], str]:
    """The first ``max_episodes`` records of each method, validated, and their length unit."""
    if not records_by_method:
        raise ValueError("records_by_method must hold at least one method")
    if isinstance(max_episodes, bool) or not isinstance(max_episodes, int) or max_episodes < 1:
        raise ValueError(f"max_episodes must be a positive int, got {max_episodes!r}")
    drawn: dict[str, list[EpisodeRecord]] = {}
    for method, records in records_by_method.items():
        chosen = list(records)[:max_episodes]
        if not chosen:
            raise ValueError(f"method {method!r} has no records to draw")
        for record in chosen:
            if not isinstance(record, EpisodeRecord):
                raise TypeError(f"records of {method!r} must be EpisodeRecord objects")
            if record.positions is None:
                raise ValueError(f"a record of {method!r} has no positions (load the JSON records)")
        drawn[method] = chosen
    units = {r.length_unit for records in drawn.values() for r in records}
    if len(units) != 1:
        raise ValueError(f"all records must share one length unit, got {sorted(units)}")
    return drawn, units.pop()


def data_extent(drawn: Mapping[str, Sequence[EpisodeRecord]], dims: int = 2) -> tuple[float, ...]:
    """``(min_0, max_0, min_1, max_1, ...)`` of the first ``dims`` coordinates of all paths.

    The margin, 5 % of the largest range, is the same on every axis.
    """
    points = np.concatenate(
        [
            p[:, :dims]
            for records in drawn.values()
            for r in records
            for p in end_effector_paths(r.positions)
        ]
    )
    low, high = points.min(axis=0), points.max(axis=0)
    margin = 0.05 * max(float((high - low).max()), 1e-9)
    return tuple(float(v) for pair in zip(low - margin, high + margin, strict=True) for v in pair)


def mark_path_ends(ax: Axes, segments: np.ndarray) -> None:
    """Start (black dot) and end (red cross) of a path given as segments ``(N-1, 2, 2|3)``."""
    ax.plot(*segments[0, 0], marker="o", color="black", ms=4)
    ax.plot(*segments[-1, 1], marker="x", color="red", ms=6)


def add_curvature_colourbar(
    figure: Figure, mappable: ScalarMappable, axes: Sequence[Axes], unit: str
) -> None:
    """The colourbar of the curvature colours beside ``axes``; ``unit`` is the length unit."""
    figure.colorbar(mappable, ax=list(axes), label=f"local curvature (1/{unit}, log scale)")


def save_figure(figure: Figure, path: str | Path) -> Path:
    """Write ``figure`` as a PNG at 100 dpi to ``path``, creating parent folders; return it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    return path


def _draw_goal(ax: Axes, goal: GoalOutline | None) -> None:
    if goal is None:
        return
    if callable(goal):
        goal(ax)
        return
    outline = np.asarray(goal, dtype=np.float64)
    if outline.ndim != 2 or outline.shape[1] != 2 or outline.shape[0] < 3:
        raise ValueError(f"goal polygon must have shape (M, 2) with M >= 3, got {outline.shape}")
    closed = np.vstack([outline, outline[:1]])
    ax.plot(closed[:, 0], closed[:, 1], color="tab:green", lw=1.5, ls="--", label="goal")


def plot_trajectories(
    records_by_method: Mapping[str, Sequence[EpisodeRecord]],
    path: str | Path,
    background: np.ndarray | None = None,
    max_episodes: int = 4,
    *,
    goal: GoalOutline | None = None,
    extent: tuple[float, float, float, float] | None = None,
    invert_y: bool = False,
) -> Path:
    """Draw agent paths, coloured by local curvature on a log scale, one panel per method.

    In the spirit of the paper's Fig. 1. Curvature uses each record's ``speed_epsilon`` (and
    smoothing); 3-D positions are projected on the x-y plane (``plots_3d`` draws them in 3-D); a
    record with several end effectors draws each one's path. The colour range is the 2nd-98th
    percentile of all plotted curvatures (values outside are clipped); undefined values are grey.

    Args:
        records_by_method: Method name → records with positions (the first ``max_episodes`` are
            drawn); two methods give the KP-vs-DP side-by-side view.
        path: Output PNG file; parent folders are created.
        background: Optional image ``(H, W, 3|4)`` spanning ``extent`` (e.g. a rendered arena).
        max_episodes: Episodes drawn per method, >= 1.
        goal: Optional goal outline: a polygon ``(M, 2)`` in position units, or a callable that
            draws on a matplotlib ``Axes``.
        extent: ``(x_min, x_max, y_min, y_max)`` (e.g. the task's ``plot.extent``); default:
            the data bounds with a 5 % margin.
        invert_y: Draw y downwards (image convention).

    Returns:
        The path written.
    """
    drawn, unit = drawn_records(records_by_method, max_episodes)
    lines, norm = curvature_lines(drawn)
    if extent is None:
        extent = data_extent(drawn)

    figure = Figure(figsize=(5.0 * len(drawn) + 1.0, 5.0), layout="constrained")
    axes = figure.subplots(1, len(drawn), squeeze=False)[0]
    collection = None
    for ax, (method, per_method) in zip(axes, lines.items(), strict=True):
        if background is not None:
            ax.imshow(background, extent=extent, origin="lower" if not invert_y else "upper")
        _draw_goal(ax, goal)
        for segments, curvature in per_method:
            collection = curvature_collection(LineCollection, segments, curvature, norm)
            ax.add_collection(collection)
            mark_path_ends(ax, segments)
        n_success = sum(r.success for r in drawn[method])
        ax.set_title(f"{method}: {len(drawn[method])} episodes, {n_success} successful")
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(*(extent[3], extent[2]) if invert_y else (extent[2], extent[3]))
        ax.set_aspect("equal")
        ax.set_xlabel(f"x ({unit})")
        ax.set_ylabel(f"y ({unit})")
    add_curvature_colourbar(figure, collection, axes, unit)
    return save_figure(figure, path)


def plot_metric_bars(
    summary: Mapping[str | tuple[str, str], ProtocolResult],
    path: str | Path,
    metrics: Sequence[str] = ("execution_time", "curvature"),
) -> Path:
    """Bar charts (mean ± std over training seeds) of metrics per method, one panel per metric.

    Args:
        summary: Method name (or ``(task, variant)``, as returned by ``evaluate_protocol``) →
            protocol result.
        path: Output PNG file; parent folders are created.
        metrics: Metric names (``protocol.METRICS`` or level metrics ``succ_<k>``); default
            execution time and curvature.

    Returns:
        The path written.
    """
    if not summary:
        raise ValueError("summary must hold at least one method")
    if len(metrics) == 0:
        raise ValueError("metrics must not be empty")
    for metric in metrics:
        metric_spec(metric)  # raises on an unknown name
    for key, result in summary.items():
        if not isinstance(result, ProtocolResult):
            raise TypeError(
                f"summary[{key!r}] must be a ProtocolResult, got {type(result).__name__}"
            )
    labels = ["/".join(key) if isinstance(key, tuple) else str(key) for key in summary]
    figure = Figure(
        figsize=(1.0 + 0.9 * len(labels) * len(metrics) + 2.0, 4.0), layout="constrained"
    )
    axes = figure.subplots(1, len(metrics), squeeze=False)[0]
    positions = np.arange(len(labels))
    for ax, metric in zip(axes, metrics, strict=True):
        stats = [result.metrics[metric] for result in summary.values()]
        means = np.array([s.mean for s in stats])
        stds = np.array([s.std for s in stats])
        ax.bar(
            positions,
            np.nan_to_num(means),
            yerr=np.nan_to_num(stds),
            capsize=4,
            color=[f"C{i}" for i in range(len(labels))],
        )
        for x, mean in zip(positions, means, strict=True):
            if math.isnan(mean):
                ax.text(x, 0, "n/a", ha="center", va="bottom")
        units = {s.unit for s in stats}
        spec = metric_spec(metric)
        ax.set_ylabel(f"{spec.label} ({', '.join(sorted(units))})")
        ax.set_xticks(positions, labels, rotation=20)
        ax.set_title(f"{spec.label} ({'higher' if spec.higher_is_better else 'lower'} is better)")
    return save_figure(figure, path)
