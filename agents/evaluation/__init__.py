"""Evaluation: trajectory metrics, the paper's protocol, rollouts and reports.

``plots`` and ``video`` are not imported here (matplotlib / OpenCV load only when used).
"""

from kan_policy.agents.evaluation.metrics import (
    ROBOT_METRIC_SETTINGS,
    MetricResult,
    TrajectoryMetricSettings,
    arc_length_weighted_curvature,
    dimensionless_squared_jerk,
    execution_time,
    local_curvature,
    mean_curvature,
    mean_score,
    speed_gated_curvature,
    steps_until_success,
    task_metric_settings,
    trajectory_metrics,
)
from kan_policy.agents.evaluation.protocol import (
    HEADLINE_RULE,
    MetricStats,
    ProtocolResult,
    evaluate_protocol,
    protocol_relative_improvements,
    relative_improvement,
    render_table_markdown,
    select_checkpoints,
)
from kan_policy.agents.evaluation.records import (
    EpisodeRecord,
    build_episode_record,
    build_task_episode_record,
    load_records_csv,
    load_records_json,
    recompute_metrics,
    save_records_csv,
    save_records_json,
)

__all__ = [
    "HEADLINE_RULE",
    "ROBOT_METRIC_SETTINGS",
    "EpisodeRecord",
    "MetricResult",
    "MetricStats",
    "ProtocolResult",
    "TrajectoryMetricSettings",
    "arc_length_weighted_curvature",
    "build_episode_record",
    "build_task_episode_record",
    "dimensionless_squared_jerk",
    "evaluate_protocol",
    "execution_time",
    "load_records_csv",
    "load_records_json",
    "local_curvature",
    "mean_curvature",
    "mean_score",
    "protocol_relative_improvements",
    "recompute_metrics",
    "relative_improvement",
    "render_table_markdown",
    "save_records_csv",
    "save_records_json",
    "select_checkpoints",
    "speed_gated_curvature",
    "steps_until_success",
    "task_metric_settings",
    "trajectory_metrics",
]
