"""The paper's protocol: top-k selection per seed, mean ± std over seeds, relative improvement."""

import math

import numpy as np
import pytest

from kan_policy.agents.evaluation.protocol import (
    evaluate_protocol,
    relative_improvement,
    render_table_markdown,
    select_checkpoints,
    summarise_checkpoints,
)
from kan_policy.agents.evaluation.records import EpisodeRecord

EPISODE_SEEDS = (100000, 100001, 100002, 100003)


def record(seed, step, training_seed=0, variant="KP-C", task="PushT", **values):
    fields = dict(
        success=False,
        score=0.5,
        progress_max=0.5,
        steps=300,
        execution_time=30.0,
        dt=0.1,
        length_unit="px",
        curvature=1.0,
        curvature_gated=1.0,
        curvature_arc_weighted=1.0,
        dsj=1e6,
        speed_epsilon=2.0,
        min_speed=10.0,
        smoothing_sigma=math.nan,
        inference_latency_ms=10.0,
    )
    fields.update(values)
    return EpisodeRecord(
        seed=seed,
        checkpoint_id=f"step={step}",
        checkpoint_step=step,
        training_seed=training_seed,
        variant=variant,
        task=task,
        **fields,
    )


def checkpoint(step, score, curvature, training_seed=0, variant="KP-C", task="PushT", **values):
    """Records of one checkpoint whose episode mean score and curvature are the given ones."""
    offsets = np.array([-0.1, 0.1, -0.05, 0.05])
    return [
        record(
            seed,
            step,
            training_seed,
            variant,
            task,
            score=score + offset,
            curvature=curvature + offset,
            **values,
        )
        for seed, offset in zip(EPISODE_SEEDS, offsets, strict=True)
    ]


def run(training_seed, scores, curvatures, variant="KP-C", task="PushT", **values):
    return [
        r
        for step, (score, curvature) in enumerate(zip(scores, curvatures, strict=True), start=1)
        for r in checkpoint(step * 50, score, curvature, training_seed, variant, task, **values)
    ]


def test_top_k_uses_the_same_selected_checkpoints_for_every_metric():
    scores = [0.3, 0.8, 0.5, 0.9, 0.2, 0.7, 0.6, 0.4]
    curvatures = [10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
    result = evaluate_protocol(run(0, scores, curvatures), "top_k", k=5)[("PushT", "KP-C")]
    best = np.argsort(scores)[::-1][:5]
    assert result.selected[0] == tuple(f"step={(i + 1) * 50}" for i in best)
    assert result.metrics["score"].mean == pytest.approx(np.mean(np.array(scores)[best]))
    assert result.metrics["curvature"].mean == pytest.approx(np.mean(np.array(curvatures)[best]))
    assert result.metrics["curvature"].unit == "1/px"
    assert result.rule == "top_k" and result.n_episodes_per_checkpoint == len(EPISODE_SEEDS)


def test_max_and_last_rules():
    scores, curvatures = [0.3, 0.9, 0.5], [1.0, 2.0, 3.0]
    records = run(0, scores, curvatures)
    best = evaluate_protocol(records, "max")[("PushT", "KP-C")]
    assert best.selected[0] == ("step=100",)
    assert best.metrics["curvature"].mean == pytest.approx(2.0)
    last = evaluate_protocol(records, "last")[("PushT", "KP-C")]
    assert last.selected[0] == ("step=150",)
    assert last.metrics["curvature"].mean == pytest.approx(3.0)


def test_ties_go_to_the_later_checkpoint():
    summaries = summarise_checkpoints(run(0, [0.6, 0.6, 0.2], [1.0, 2.0, 3.0]))
    assert select_checkpoints(summaries, "max")[0].checkpoint_step == 100


def test_mean_and_std_over_training_seeds():
    scores = {0: [0.2, 0.9, 0.5], 1: [0.8, 0.1, 0.3], 2: [0.4, 0.45, 0.7]}
    curvatures = {0: [5.0, 6.0, 7.0], 1: [1.0, 2.0, 3.0], 2: [8.0, 9.0, 4.0]}
    records = [r for seed in scores for r in run(seed, scores[seed], curvatures[seed])]
    result = evaluate_protocol(records, "top_k", k=2)[("PushT", "KP-C")]
    per_seed = []
    for seed in scores:
        best = np.argsort(scores[seed])[::-1][:2]
        per_seed.append(np.mean(np.array(curvatures[seed])[best]))
    stats = result.metrics["curvature"]
    assert stats.mean == pytest.approx(np.mean(per_seed))
    assert stats.std == pytest.approx(np.std(per_seed))
    assert [stats.per_seed[s] for s in scores] == pytest.approx(per_seed)
    assert stats.n_seeds == 3 and result.n_training_seeds == 3
    sample = evaluate_protocol(records, "top_k", k=2, ddof=1)[("PushT", "KP-C")]
    assert sample.metrics["curvature"].std == pytest.approx(np.std(per_seed, ddof=1))


def test_nan_episodes_are_excluded_and_counted():
    records = checkpoint(50, 0.5, 2.0)
    records[0] = record(EPISODE_SEEDS[0], 50, curvature=math.nan, dsj=math.nan)
    result = evaluate_protocol(records)[("PushT", "KP-C")]
    defined = [r.curvature for r in records[1:]]
    assert result.metrics["curvature"].mean == pytest.approx(np.mean(defined))
    assert result.metrics["curvature"].n_nan == 1
    assert result.metrics["dsj"].n_nan == 1
    assert result.metrics["score"].n_nan == 0


def test_success_is_a_percentage_and_success_only_time():
    records = [
        record(100000, 50, success=True, execution_time=4.0),
        record(100001, 50, success=True, execution_time=6.0),
        record(100002, 50, success=False, execution_time=30.0),
        record(100003, 50, success=False, execution_time=30.0),
    ]
    result = evaluate_protocol(records)[("PushT", "KP-C")]
    assert result.metrics["success"].mean == pytest.approx(50.0)
    assert result.metrics["success"].unit == "%"
    assert result.metrics["execution_time"].mean == pytest.approx(17.5)
    assert result.metrics["execution_time_success"].mean == pytest.approx(5.0)
    assert result.metrics["execution_time_success"].n_nan == 0


def test_inconsistent_inputs_are_rejected():
    records = checkpoint(50, 0.5, 1.0) + checkpoint(100, 0.5, 1.0)[:3]
    with pytest.raises(ValueError, match="different episode seeds"):
        evaluate_protocol(records)
    with pytest.raises(ValueError, match="duplicated episode seeds"):
        evaluate_protocol(checkpoint(50, 0.5, 1.0) * 2)
    with pytest.raises(ValueError, match="rule"):
        evaluate_protocol(checkpoint(50, 0.5, 1.0), "best")
    with pytest.raises(ValueError, match="k must"):
        evaluate_protocol(checkpoint(50, 0.5, 1.0), k=0)
    with pytest.raises(ValueError, match="records"):
        evaluate_protocol([])


class TestRelativeImprovement:
    def test_sign_follows_metric_direction(self):
        higher = relative_improvement({"a": 0.9}, {"a": 0.6}, higher_is_better=True)
        assert higher.percent == pytest.approx(50.0)
        worse = relative_improvement({"a": 0.3}, {"a": 0.6}, higher_is_better=True)
        assert worse.percent == pytest.approx(-50.0)
        lower = relative_improvement({"a": 8.0}, {"a": 10.0}, higher_is_better=False)
        assert lower.percent == pytest.approx(20.0)

    def test_average_over_tasks_excluding_zero_baselines(self):
        result = relative_improvement(
            {"a": 0.9, "b": 0.5, "c": 0.4, "d": 0.2},
            {"a": 0.6, "b": 0.5, "c": 0.0, "d": math.nan},
            higher_is_better=True,
            metric="success",
        )
        assert result.percent == pytest.approx((50.0 + 0.0) / 2)
        assert result.per_task == pytest.approx({"a": 50.0, "b": 0.0})
        assert result.excluded == ("c", "d")

    def test_mismatched_tasks(self):
        with pytest.raises(ValueError, match="same tasks"):
            relative_improvement({"a": 1.0}, {"b": 1.0}, higher_is_better=True)


def test_table_layout_and_relative_improvements():
    records = []
    for seed in range(3):
        records += run(seed, [0.5, 0.6], [2.0, 2.0], "DP-C", success=True)
        records += run(seed, [0.7, 0.8], [1.5, 1.5], "KP-C", success=True)
        records += run(seed, [0.5, 0.6], [3.0, 3.0], "DP-T", success=False)
        records += run(seed, [0.5, 0.6], [3.0, 3.0], "KP-T", success=False)
    results = evaluate_protocol(records, "top_k", k=5)
    paper = {("PushT", "DP-C"): {"success": 80.0, "curvature": 4.0}}
    paper[("PushT", "KP-C")] = {"success": 88.0, "curvature": 3.0}
    table = render_table_markdown(results, paper=paper)
    lines = [line for line in table.splitlines() if line.startswith("|")]
    methods = [line.split("|")[2].strip() for line in lines[2:]]
    assert methods == [
        "DP-C",
        "KP-C",
        "DP-T",
        "KP-T",
        "KP-C vs DP-C",
        "KP-T vs DP-T",
        "average RI KP-C vs DP-C",
        "average RI KP-T vs DP-T",
    ]
    header = [cell.strip() for cell in lines[0].split("|")[1:-1]]
    assert header[2:6] == ["Success (%) ↑", "Time (s) ↓", "Cur (1/px) ↓", "DSJ (1) ↓"]
    assert header[6:] == ["Paper Success", "Paper Time", "Paper Cur", "Paper DSJ"]
    kp_c_row = [cell.strip() for cell in lines[6].split("|")[1:-1]]
    # Cur: lower is better, (1.5 - 2.0) / 2.0 -> +25 %; success equal -> 0; paper success +10 %.
    assert kp_c_row[4] == "+25.0 %"
    assert kp_c_row[2] == "+0.0 %"
    assert kp_c_row[6] == "+10.0 %" and kp_c_row[8] == "+25.0 %"
    kp_t_row = [cell.strip() for cell in lines[7].split("|")[1:-1]]
    assert kp_t_row[2] == "n/a"  # 0 % baseline success: excluded
    assert "Success, KP-T vs DP-T: excluded tasks PushT" in table
    assert "top-5" in table and "3 training seeds" in table
