"""Succ-k: stage counts from the outcome rule, in records and files, and the reported levels."""

import csv
import dataclasses
import json

import numpy as np
import pytest

from kan_policy.agents.evaluation.comparison import protocol_json, protocol_results, render_report
from kan_policy.agents.evaluation.protocol import (
    TABLE_METRICS,
    evaluate_protocol,
    level_metric,
    metric_spec,
    summarise_checkpoints,
    with_level_metrics,
)
from kan_policy.agents.evaluation.records import (
    EpisodeRecord,
    build_task_episode_record,
    load_records_csv,
    load_records_json,
    save_records_csv,
    save_records_json,
)
from kan_policy.agents.evaluation.summary_table import SUMMARY_METRICS, format_results_table
from kan_policy.envs import get_task
from kan_policy.envs.task_registry import EpisodeOutcome

KITCHEN = get_task("KP/Kitchen-v0")
PUSHT = get_task("KP/PushT-v0")
COUNTS = (0, 1, 1, 3, 4, 5)  # Succ-1..5 = 5/6, 3/6, 3/6, 2/6, 1/6
EXPECTED_PERCENT = {k: 100.0 * sum(c >= k for c in COUNTS) / len(COUNTS) for k in range(1, 6)}


def kitchen_info(count: int, steps: int = 12) -> dict[str, np.ndarray]:
    """Per-step ``num_completed`` rising to ``count`` (then held), and ``is_success``."""
    completed = np.minimum(np.arange(steps), count).astype(np.int64)
    return {"num_completed": completed, "is_success": completed >= 5}


def kitchen_records(
    counts=COUNTS, *, variant="KP-C", training_seed=0, step=100
) -> list[EpisodeRecord]:
    theta = np.linspace(0.0, np.pi, 13)
    positions = 0.1 * np.stack([np.cos(theta), np.sin(theta), theta], axis=1)
    return [
        build_task_episode_record(
            KITCHEN,
            info=kitchen_info(count),
            positions=positions,
            steps=12,
            seed=KITCHEN.test_start_seed + i,
            inference_latency_ms=1.0,
            checkpoint_id=f"step_{step}",
            checkpoint_step=step,
            training_seed=training_seed,
            variant=variant,
            task=KITCHEN.env_id,
        )
        for i, count in enumerate(counts)
    ]


def kitchen_comparison_records() -> list[EpisodeRecord]:
    """DP-C and KP-C, training seeds 0 and 1, snapshots at steps 100 and 200."""
    return [
        record
        for variant in ("DP-C", "KP-C")
        for seed in (0, 1)
        for step in (100, 200)
        for record in kitchen_records(variant=variant, training_seed=seed, step=step)
    ]


def pusht_records() -> list[EpisodeRecord]:
    theta = np.linspace(0.0, np.pi, 13)
    positions = np.stack([256 + 100 * np.cos(theta), 256 + 100 * np.sin(theta)], axis=1)
    return [
        build_task_episode_record(
            PUSHT,
            info={"coverage": np.array([0.2, coverage])},
            positions=positions,
            steps=12,
            seed=PUSHT.test_start_seed + i,
            inference_latency_ms=1.0,
            checkpoint_id="step_100",
            checkpoint_step=100,
            training_seed=0,
            variant="KP-C",
            task=PUSHT.env_id,
        )
        for i, coverage in enumerate((0.5, 0.97))
    ]


# --------------------------------------------------------------------------- the outcome rule


def test_kitchen_outcome_counts_the_most_subtasks_completed():
    info = {"num_completed": np.array([0, 1, 1, 3, 3]), "is_success": np.zeros(5, bool)}
    outcome = KITCHEN.episode_outcome(info)
    assert outcome.stages_completed == 3 and type(outcome.stages_completed) is int
    assert outcome.score == pytest.approx(3 / 7) and outcome.success is False
    done = KITCHEN.episode_outcome(kitchen_info(5))
    assert (done.stages_completed, done.success) == (5, True)


def test_kitchen_declares_succ_1_to_5_of_its_7_subtasks():
    assert KITCHEN.stage_count == 7
    assert KITCHEN.success_levels == (1, 2, 3, 4, 5)
    assert (PUSHT.stage_count, PUSHT.success_levels) == (0, ())


@pytest.mark.parametrize("count", [-1, True, 1.0])
def test_outcome_rejects_a_bad_stage_count(count):
    with pytest.raises((TypeError, ValueError), match="stages_completed"):
        EpisodeOutcome(success=False, score=0.0, stages_completed=count)


@pytest.mark.parametrize(
    ("stage_count", "rule_count"),
    [(7, None), (0, 2), (3, 4)],  # missing count, count without a declared one, too many
)
def test_episode_outcome_checks_the_rule_against_the_stage_count(stage_count, rule_count):
    spec = dataclasses.replace(
        KITCHEN,
        stage_count=stage_count,
        success_levels=(),
        outcome=lambda info: EpisodeOutcome(False, 0.0, stages_completed=rule_count),
    )
    with pytest.raises(ValueError, match="stages_completed"):
        spec.episode_outcome(kitchen_info(1))


# --------------------------------------------------------------------------- spec validation


@pytest.mark.parametrize(
    ("stage_count", "levels"),
    [
        (7, (0, 1)),  # not positive
        (7, (2, 1)),  # not increasing
        (7, (1, 1)),  # repeated
        (7, (1, 8)),  # more than the task can complete
        (0, (1,)),  # levels without a stage count
        (7, (True,)),
        (7, (1.0,)),
    ],
)
def test_spec_rejects_bad_success_levels(stage_count, levels):
    with pytest.raises(ValueError, match="success_levels"):
        dataclasses.replace(KITCHEN, stage_count=stage_count, success_levels=levels)


@pytest.mark.parametrize("stage_count", [-1, True, 2.0])
def test_spec_rejects_a_bad_stage_count(stage_count):
    with pytest.raises(ValueError, match="stage_count"):
        dataclasses.replace(PUSHT, stage_count=stage_count)


def test_spec_accepts_levels_up_to_the_stage_count():
    spec = dataclasses.replace(KITCHEN, success_levels=[1, 7])
    assert spec.success_levels == (1, 7)


# --------------------------------------------------------------------------- records and files


def test_record_keeps_the_count_through_json_and_csv(tmp_path):
    records = kitchen_records()
    assert [r.stages_completed for r in records] == list(COUNTS)
    assert load_records_json(save_records_json(records, tmp_path / "r.json")) == records
    loaded = load_records_csv(save_records_csv(records, tmp_path / "r.csv"))
    assert [r.stages_completed for r in loaded] == list(COUNTS)


def test_files_written_before_the_field_still_load(tmp_path):
    records = kitchen_records()
    path = save_records_json(records, tmp_path / "old.json")
    payload = json.loads(path.read_text())
    for entry in payload["records"]:
        del entry["stages_completed"]
    path.write_text(json.dumps(payload))
    assert all(r.stages_completed is None for r in load_records_json(path))

    path = save_records_csv(records, tmp_path / "old.csv")
    with path.open(newline="") as file:
        rows = list(csv.DictReader(file))
    columns = [c for c in rows[0] if c != "stages_completed"]
    with path.open("w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    old = load_records_csv(path)
    assert [r.stages_completed for r in old] == [None] * len(COUNTS)
    assert [r.score for r in old] == [r.score for r in records]


def test_tasks_without_a_count_write_no_field(tmp_path):
    records = pusht_records()
    assert all(r.stages_completed is None for r in records)
    assert "stages_completed" not in records[0].scalars()
    header = save_records_csv(records, tmp_path / "p.csv").read_text().splitlines()[0]
    assert "stages_completed" not in header
    text = save_records_json(records, tmp_path / "p.json").read_text()
    assert "stages_completed" not in text
    assert records[0] != dataclasses.replace(records[0], stages_completed=0)


def test_record_rejects_a_bad_stage_count():
    (record,) = kitchen_records(counts=(2,))
    for bad in (-1, True, 2.5):
        with pytest.raises((TypeError, ValueError), match="stages_completed"):
            dataclasses.replace(record, stages_completed=bad)


# --------------------------------------------------------------------------- summaries


def test_summary_gives_the_succ_k_fractions():
    (summary,) = summarise_checkpoints(kitchen_records())
    for k, percent in EXPECTED_PERCENT.items():
        assert summary.values[level_metric(k)] == pytest.approx(percent)
    assert summary.values[level_metric(1)] == pytest.approx(100 * 5 / 6)
    assert summary.values[level_metric(5)] == pytest.approx(100 * 1 / 6)
    assert summary.values["success"] == pytest.approx(100 * 1 / 6)

    table, (row,) = format_results_table(kitchen_records())
    header = table.splitlines()[0]
    labels = [f"Succ-{k} [%]" for k in range(1, 6)]
    assert all(label in header for label in labels)
    assert header.index("Success [%]") < header.index("Succ-1 [%]") < header.index("Score [1]")
    assert [row[f"succ_{k}"] for k in range(1, 6)] == pytest.approx(list(EXPECTED_PERCENT.values()))
    assert row["succ_3_unit"] == "%"


def test_pusht_summary_has_no_succ_k_columns():
    table, rows = format_results_table(pusht_records())
    assert "Succ-" not in table
    assert all(not key.startswith("succ_") for key in rows[0])
    assert [key for key in rows[0] if not key.endswith("_unit")] == [
        "variant",
        "checkpoint",
        "episodes",
        *SUMMARY_METRICS,
    ]
    assert with_level_metrics(TABLE_METRICS, [PUSHT.env_id, "not-registered"]) == TABLE_METRICS


def test_protocol_averages_succ_k_over_selected_checkpoints_and_seeds():
    records = [
        *kitchen_records(training_seed=0, step=100),
        *kitchen_records(counts=(5,) * 6, training_seed=0, step=200),
        *kitchen_records(counts=(0,) * 6, training_seed=1, step=100),
    ]
    (result,) = evaluate_protocol(records, "top_k", k=2).values()
    seed0 = {k: (EXPECTED_PERCENT[k] + 100.0) / 2 for k in EXPECTED_PERCENT}  # both checkpoints
    for k in range(1, 6):
        stats = result.metrics[level_metric(k)]
        assert stats.per_seed == pytest.approx({0: seed0[k], 1: 0.0})
        assert stats.mean == pytest.approx(seed0[k] / 2) and stats.unit == "%"
    assert level_metric(6) not in result.metrics


def test_comparison_report_and_protocol_json_have_succ_k():
    records = kitchen_comparison_records()
    results = protocol_results(records, top_k=2)
    text = render_report(results, records, ["DP-C", "KP-C"], [], top_k=2)
    headline, intervals = text.split("## Confidence intervals")
    for part in (headline, intervals.split("The paper's claims")[0]):
        assert all(f"Succ-{k}" in part for k in range(1, 6)) and "Succ-6" not in part
    metrics = protocol_json(results)["top_k"]["KP/Kitchen-v0|KP-C"]["metrics"]
    assert metrics["succ_1"]["mean"] == pytest.approx(EXPECTED_PERCENT[1])


def test_level_metric_specs():
    spec = metric_spec("succ_4")
    assert (spec.label, spec.unit, spec.higher_is_better) == ("Succ-4", "%", True)
    for name in ("succ_0", "succ_", "succ_01", "succ_x"):
        with pytest.raises(ValueError, match="must be one of"):
            metric_spec(name)


def test_a_mixed_table_leaves_succ_k_undefined_for_other_tasks():
    table, rows = format_results_table([*kitchen_records(), *pusht_records()])
    assert "Succ-1 [%]" in table.splitlines()[0] and len(rows) == 2  # one row per task
    assert np.isnan([row["succ_1"] for row in rows]).tolist() == [False, True]


def test_pair_intervals_reports_the_tasks_succ_k_by_default(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).parents[1] / "recipes" / "benchmarks" / "pair_intervals.py"
    files = []
    for variant, counts in (("DP-C", [0, 1, 1, 2]), ("KP-C", [1, 2, 3, 5])):
        path = tmp_path / f"{variant}.json"
        save_records_json(kitchen_records(counts, variant=variant), path)
        files.append(str(path))
    result = subprocess.run(
        [sys.executable, str(script), *files], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr[-2000:]
    lines = {line.split(":")[0]: line for line in result.stdout.splitlines()}
    assert {"succ_1", "succ_5", "success"} <= set(lines)
    assert "KP-C [100, 100]" in lines["succ_1"]  # every KP-C episode completes one subtask
    assert "DP-C [0, 0]" in lines["succ_5"]  # no DP-C episode completes five


def test_pair_intervals_compares_one_variant_on_two_tasks(tmp_path):
    """Delta vs absolute actions: one variant, two env ids, labelled by task."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).parents[1] / "recipes" / "benchmarks" / "pair_intervals.py"
    files = []
    for task, counts in (("KP/Can-v0", [0, 0, 0, 0]), ("KP/CanAbs-v0", [5, 5, 5, 5])):
        records = [dataclasses.replace(r, task=task) for r in kitchen_records(counts)]
        path = tmp_path / f"{task.replace('/', '_')}.json"
        save_records_json(records, path)
        files.append(str(path))
    result = subprocess.run(
        [sys.executable, str(script), *files], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr[-2000:]
    lines = {line.split(":")[0]: line for line in result.stdout.splitlines()}
    assert result.stdout.startswith("KP-C: KP/CanAbs-v0 vs KP/Can-v0")
    assert "KP/Can-v0 [0, 0]" in lines["success"] and "KP/CanAbs-v0 [100, 100]" in lines["success"]

    # Two variants on two tasks say nothing about either difference: refused.
    save_records_json(kitchen_records(variant="DP-C"), tmp_path / "dp.json")
    mixed = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "dp.json"), files[1]],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert mixed.returncode != 0 and "one variant on two tasks" in mixed.stderr


def test_pair_intervals_picks_two_runs_of_one_csv_file(tmp_path):
    import importlib.util
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).parents[1] / "recipes" / "benchmarks" / "pair_intervals.py"
    both = tmp_path / "results.csv"
    save_records_csv(
        [
            *kitchen_records([0, 1, 1, 2], variant="DP-T"),
            *kitchen_records([1, 2, 3, 5], variant="KP-T"),
        ],
        both,
    )
    command = [sys.executable, str(script), str(both), str(both), "--variants", "DP-T", "KP-T"]
    picked = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert picked.returncode == 0, picked.stderr[-2000:]
    lines = {line.split(":")[0]: line for line in picked.stdout.splitlines()}
    assert "KP-T [100, 100]" in lines["succ_1"] and "DP-T [0, 0]" in lines["succ_5"]

    spec = importlib.util.spec_from_file_location("pair_intervals", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert {r.variant for r in module.load_run(str(both), "KP-T", None)} == {"KP-T"}
    with pytest.raises(ValueError, match="pick one with --variants"):
        module.load_run(str(both), None, None)
    with pytest.raises(ValueError, match="no records of variant 'BET'"):
        module.load_run(str(both), "BET", None)
