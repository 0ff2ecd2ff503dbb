"""End-effector paths in 3-D, coloured by local curvature: the paper's Fig. 1 view of robot tasks.

The 3-D sibling of :func:`kan_policy.agents.evaluation.plots.plot_trajectories`: the same record
selection, curvature, colour scale and markers, drawn on ``matplotlib.figure.Figure`` (Agg).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Line3DCollection

from kan_policy.agents.evaluation.plots import (
    add_curvature_colourbar,
    curvature_collection,
    curvature_lines,
    data_extent,
    drawn_records,
    mark_path_ends,
    save_figure,
)
from kan_policy.agents.evaluation.records import EpisodeRecord

Extent3D = tuple[float, float, float, float, float, float]


def trajectory_figure_3d(
    records_by_method: Mapping[str, Sequence[EpisodeRecord]],
    max_episodes: int = 4,
    *,
    extent: Extent3D | None = None,
) -> Figure:
    """The figure of :func:`plot_trajectories_3d`, not saved.

    Each axes (one per method, in order) holds one ``Line3DCollection`` per end-effector path,
    its array the curvature of each segment (1/length, masked where undefined).
    """
    drawn, unit = drawn_records(records_by_method, max_episodes)
    for method, records in drawn.items():
        for record in records:
            if record.positions.shape[-1] != 3:
                raise ValueError(
                    f"records of {method!r} must have 3-D positions (N, 3) or (N, E, 3), "
                    f"got {record.positions.shape}"
                )
    if extent is None:
        extent = data_extent(drawn, dims=3)
    bounds = np.asarray(extent, dtype=np.float64)
    if bounds.shape != (6,) or not np.all(np.isfinite(bounds)):
        raise ValueError(
            "extent must be 6 finite values (x_min, x_max, y_min, y_max, z_min, z_max), "
            f"got {extent}"
        )
    low, high = bounds[0::2], bounds[1::2]
    if not np.all(high > low):
        raise ValueError(f"extent must have max > min on every axis, got {extent}")
    # Equal scales, except that no side is drawn under a quarter of the longest: a flat path
    # (e.g. the gripper at one height) would otherwise squash its panel to a sliver.
    box = np.maximum(high - low, 0.25 * (high - low).max())
    lines, norm = curvature_lines(drawn, dims=3)

    figure = Figure(figsize=(5.0 * len(drawn) + 1.0, 5.0), layout="constrained")
    axes = [figure.add_subplot(1, len(drawn), i + 1, projection="3d") for i in range(len(drawn))]
    collection = None
    for ax, (method, per_method) in zip(axes, lines.items(), strict=True):
        for segments, curvature in per_method:
            collection = curvature_collection(Line3DCollection, segments, curvature, norm)
            ax.add_collection3d(collection)
            mark_path_ends(ax, segments)
        ax.set_title(method)
        ax.set_xlim(low[0], high[0])
        ax.set_ylim(low[1], high[1])
        ax.set_zlim(low[2], high[2])
        ax.set_box_aspect(tuple(box))
        ax.set_facecolor("none")  # an opaque panel would hide the z label of the one before
        ax.set_xlabel(f"x ({unit})")
        ax.set_ylabel(f"y ({unit})")
        ax.set_zlabel(f"z ({unit})")
    add_curvature_colourbar(figure, collection, axes, unit)
    return figure


def plot_trajectories_3d(
    records_by_method: Mapping[str, Sequence[EpisodeRecord]],
    path: str | Path,
    max_episodes: int = 4,
    *,
    extent: Extent3D | None = None,
) -> Path:
    """Draw 3-D end-effector paths coloured by local curvature, one 3-D panel per method.

    Curvature, its log colour range (2nd-98th percentile of all drawn values, shared by the
    panels; undefined values grey) and the start/end markers are those of ``plot_trajectories``;
    a record with several end effectors draws each one's path. The box aspect follows the axis
    ranges (no side under a quarter of the longest), so lengths compare across axes.

    Args:
        records_by_method: Method name (the panel title) → records with positions ``(N, 3)`` or
            ``(N, E, 3)`` (the first ``max_episodes`` are drawn); two methods give the KP-vs-DP
            side-by-side view.
        path: Output PNG file; parent folders are created.
        max_episodes: Episodes drawn per method, >= 1.
        extent: ``(x_min, x_max, y_min, y_max, z_min, z_max)`` in the records' length unit;
            default: the data bounds with a margin of 5 % of the largest range.

    Returns:
        The path written.
    """
    return save_figure(trajectory_figure_3d(records_by_method, max_episodes, extent=extent), path)
