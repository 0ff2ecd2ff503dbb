"""A plain-text table of one or more evaluated checkpoints (what recipes print at the end)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from kan_policy.agents.evaluation.protocol import (
    format_number,
    metric_spec,
    summarise_checkpoints,
    with_level_metrics,
)
from kan_policy.agents.evaluation.records import EpisodeRecord

SUMMARY_METRICS = (
    "success",
    "score",
    "execution_time",
    "curvature",
    "curvature_gated",
    "dsj",
    "inference_latency_ms",
)


def format_results_table(records: Sequence[EpisodeRecord]) -> tuple[str, list[dict[str, Any]]]:
    """Episode means per checkpoint as a markdown table, plus the same numbers as JSON rows.

    The columns are :data:`SUMMARY_METRICS`, with the Succ-k columns of tasks that declare
    ``success_levels`` after success.

    Args:
        records: Episode records of one or more checkpoints.

    Returns:
        ``(table text, [{"variant", "checkpoint", "episodes", metric: value, metric_unit: unit}])``.
    """
    summaries = summarise_checkpoints(records)
    metrics = with_level_metrics(SUMMARY_METRICS, {s.task for s in summaries})
    header = ["variant", "checkpoint", "episodes"]
    for metric in metrics:
        spec = metric_spec(metric)
        header.append(f"{spec.label} [{spec.unit_for(summaries[0].length_unit)}]")
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    rows = []
    for summary in summaries:
        row: dict[str, Any] = {
            "variant": summary.variant,
            "checkpoint": summary.checkpoint_id,
            "episodes": summary.n_episodes,
        }
        cells = [summary.variant, summary.checkpoint_id, str(summary.n_episodes)]
        for metric in metrics:
            value = summary.values.get(metric, math.nan)  # NaN: another task's level
            row[metric] = value
            row[f"{metric}_unit"] = metric_spec(metric).unit_for(summary.length_unit)
            cells.append(format_number(value))
        rows.append(row)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines), rows
