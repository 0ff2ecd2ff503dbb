"""A plain-text table of one or more evaluated checkpoints (what recipes print at the end)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from kan_policy.agents.evaluation.protocol import METRICS, format_number, summarise_checkpoints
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

    Args:
        records: Episode records of one or more checkpoints.

    Returns:
        ``(table text, [{"variant", "checkpoint", "episodes", metric: value, metric_unit: unit}])``.
    """
    summaries = summarise_checkpoints(records)
    header = ["variant", "checkpoint", "episodes"]
    for metric in SUMMARY_METRICS:
        spec = METRICS[metric]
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
        for metric in SUMMARY_METRICS:
            value = summary.values[metric]
            row[metric] = value
            row[f"{metric}_unit"] = METRICS[metric].unit_for(summary.length_unit)
            cells.append(format_number(value))
        rows.append(row)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines), rows
