"""The figures and videos of an evaluation folder: paths over the task's plot area, bars, MP4s."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from kan_policy.agents.evaluation.plots import plot_metric_bars, plot_trajectories
from kan_policy.agents.evaluation.plots_3d import plot_trajectories_3d
from kan_policy.agents.evaluation.protocol import ProtocolResult, evaluate_protocol
from kan_policy.agents.evaluation.records import EpisodeRecord
from kan_policy.agents.evaluation.video import write_mp4
from kan_policy.envs.task_registry import TaskSpec, resolve

BAR_METRICS = ("success", "execution_time", "curvature")


def write_trajectory_figure(
    records_by_method: Mapping[str, Sequence[EpisodeRecord]],
    path: Path,
    task: TaskSpec,
    max_episodes: int = 4,
) -> list[Path]:
    """End-effector paths of the first episodes over the task's plot area, colour = curvature.

    3-D positions (robot tasks) are also drawn in 3-D, in ``<stem>_3d.png`` beside ``path``.

    Args:
        records_by_method: Panel title → records with positions (one panel each, side by side).
        path: Output PNG of the x-y figure.
        task: The task: plot extent (x-y figure only), goal outline, y direction.
        max_episodes: Episodes drawn per panel.

    Returns:
        The files written: ``path``, then the 3-D figure if there is one.
    """
    goal = resolve(task.plot.goal) if task.plot.goal is not None else None
    written = [
        plot_trajectories(
            records_by_method,
            path,
            max_episodes=max_episodes,
            goal=goal() if goal is not None else None,
            extent=task.plot.extent,
            invert_y=task.plot.invert_y,
        )
    ]
    drawn = [r for records in records_by_method.values() for r in list(records)[:max_episodes]]
    if all(r.positions.shape[-1] == 3 for r in drawn):
        path_3d = path.with_name(f"{path.stem}_3d{path.suffix}")
        written.append(plot_trajectories_3d(records_by_method, path_3d, max_episodes))
    return written


def write_checkpoint_bars(
    records_by_method: Mapping[str, Sequence[EpisodeRecord]],
    path: Path,
    metrics: Sequence[str] = BAR_METRICS,
) -> Path:
    """Bar charts of episode means per checkpoint (one checkpoint per method, so no error bars).

    Args:
        records_by_method: Bar label → records of ONE checkpoint.
        path: Output PNG.
        metrics: Metrics drawn, one panel each.

    Returns:
        The path written.
    """
    summary: dict[str, ProtocolResult] = {}
    for method, records in records_by_method.items():
        (result,) = evaluate_protocol(records, "last").values()
        summary[method] = result
    return plot_metric_bars(summary, path, metrics)


def write_protocol_bars(
    results: Mapping[tuple[str, str], ProtocolResult],
    path: Path,
    metrics: Sequence[str] = BAR_METRICS,
) -> Path:
    """Bar charts (mean ± std over training seeds) of protocol results, one bar per variant."""
    return plot_metric_bars({variant: r for (_, variant), r in results.items()}, path, metrics)


def write_videos(videos: Mapping[int, np.ndarray], directory: Path, task: TaskSpec) -> list[Path]:
    """``directory/episode_<seed>.mp4`` for every rendered episode, in real time.

    Args:
        videos: Seed → RGB frames ``(T, H, W, 3)`` uint8.
        directory: Output folder.
        task: The task (its control rate is the frame rate).

    Returns:
        The files written, by seed.
    """
    return [
        write_mp4(frames, directory / f"episode_{seed}.mp4", fps=1.0 / task.control_dt)
        for seed, frames in sorted(videos.items())
    ]
