"""recipes/compare.py: the report on synthetic records, run configs, bad input, and a smoke run."""

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kan_policy.agents.evaluation.records import EpisodeRecord, load_records_json

REPO = Path(__file__).resolve().parents[1]
RECIPES = REPO / "recipes"
TASK = "KP/PushTKeypoints-v0"
METHODS = ["DP-C", "KP-C", "DP-T", "KP-T"]
# Per method: (successes of the 2 episodes of the good checkpoint, its execution time in s).
GOOD_CHECKPOINT = {
    "DP-C": ((True, False), 4.0),
    "KP-C": ((True, True), 2.0),
    "DP-T": ((False, False), 5.0),
    "KP-T": ((True, False), 4.0),
}


def make_record(variant, training_seed, checkpoint_id, step, seed, success, score, time_s):
    positions = np.column_stack([np.linspace(100, 300, 6), [100, 120, 150, 150, 160, 200]])
    return EpisodeRecord(
        seed=seed,
        success=success,
        score=score,
        progress_max=score * 0.95,
        steps=round(time_s / 0.1),
        execution_time=time_s,
        dt=0.1,
        length_unit="px",
        curvature=0.01,
        curvature_gated=0.01,
        curvature_arc_weighted=0.01,
        dsj=1e6,
        speed_epsilon=2.0,
        min_speed=10.0,
        smoothing_sigma=math.nan,
        inference_latency_ms=5.0,
        checkpoint_id=checkpoint_id,
        checkpoint_step=step,
        training_seed=training_seed,
        variant=variant,
        task=TASK,
        positions=positions,
    )


def synthetic_records():
    """2 training seeds x 2 checkpoints x 2 episodes per method; ``good`` wins on score."""
    records = []
    for variant, (successes, time_s) in GOOD_CHECKPOINT.items():
        for training_seed in (0, 1):
            for seed, success in zip((100000, 100001), successes, strict=True):
                records.append(
                    make_record(variant, training_seed, "good", 10, seed, success, 0.9, time_s)
                )
                records.append(
                    make_record(variant, training_seed, "last", 20, seed, False, 0.1, 30.0)
                )
    return records


@pytest.fixture
def compare(monkeypatch):
    """The ``compare`` recipe module, imported in this process."""
    from kan_policy.agents.evaluation import comparison

    return comparison


def test_report_has_table_i_layout_improvements_the_paper_block_and_intervals(compare, tmp_path):
    records = synthetic_records()
    text = compare.write_comparison(
        records, tmp_path, methods=METHODS, top_k=1, settings_lines=["- Wall time: 1.0 min"]
    )
    assert (tmp_path / "table.md").read_text() == text
    headline = text.split("## Headline: top_k selection")[1].split("## max selection")[0]
    # top-1 = the "good" checkpoint of every seed. Success: KP-C 100 % vs DP-C 50 % -> +100 %;
    # time: KP-C 2 s vs DP-C 4 s -> -(2 - 4) / 4 = +50 %. DP-T has 0 % success: RI undefined.
    (kp_c_row,) = [line for line in headline.splitlines() if "| KP-C vs DP-C |" in line]
    assert "+100.0 %" in kp_c_row.split("|")[3] and "+50.0 %" in kp_c_row.split("|")[4]
    (kp_t_row,) = [line for line in headline.splitlines() if "| KP-T vs DP-T |" in line]
    assert kp_t_row.split("|")[3].strip() == "n/a"
    assert "+20.0 %" in kp_t_row.split("|")[4]
    for method in METHODS:
        assert f"| {TASK} | {method} |" in headline
    assert "Paper Success" in headline
    # The paper's Table I: KP-C 84.7 % vs DP-C 76.7 % success -> +10.4 %.
    assert kp_c_row.split("|")[7].strip() == "+10.4 %"
    assert "## Confidence intervals and the paper's claims" in text
    assert "KP-C vs DP-C, success +6.06 % (paper)" in text
    assert "- Wall time: 1.0 min" in text
    # "last" selects the step-20 checkpoint everywhere: 0 % success, 30 s.
    last = text.split("## last selection")[1]
    (dp_c_last,) = [line for line in last.splitlines() if f"| {TASK} | DP-C |" in line]
    assert (
        dp_c_last.split("|")[3].strip() == "0 ± 0" and dp_c_last.split("|")[4].strip() == "30 ± 0"
    )
    assert f"- {TASK} KP-C: seed 0: good; seed 1: good" in text

    protocol = json.loads((tmp_path / "protocol.json").read_text())
    assert protocol["top_k"][f"{TASK}|KP-C"]["metrics"]["success"]["mean"] == 100.0
    assert protocol["max"][f"{TASK}|DP-C"]["metrics"]["execution_time"]["mean"] == 4.0
    assert len(load_records_json(tmp_path / "results.json")) == len(records)
    for figure in ("trajectories.png", "metrics.png"):
        assert (tmp_path / figure).stat().st_size > 0


def test_table_ii_trains_its_rows_and_reports_the_paper_table_ii_beside_ours(compare, tmp_path):
    assert compare.build_parser().parse_args(["--table", "II"]).variants is None
    assert compare.table_variants("II") == (
        "dp_c", "dp_c_groupkan", "bet", "bet_groupkan", "ibc", "ibc_groupkan",
    )  # fmt: skip
    labels = {"DP-C": "BET", "KP-C": "BET+Group-KAN"}
    records = [
        dataclasses.replace(r, variant=labels[r.variant])
        for r in synthetic_records()
        if r.variant in labels
    ]
    text = compare.write_comparison(
        records, tmp_path, methods=list(labels.values()), top_k=1, table="II"
    )
    assert text.startswith(f"# {TASK}: the KAN Policy paper's Table II layout")
    headline = text.split("## Headline: top_k selection")[1].split("## max selection")[0]
    (pair_row,) = [line for line in headline.splitlines() if "| BET+Group-KAN vs BET |" in line]
    # The paper's Table II: BET+Group-KAN 43.3 % vs BET 34.7 % success -> +24.8 %.
    assert pair_row.split("|")[7].strip() == "+24.8 %"
    assert "Paper Table III" not in text


def test_variant_prefixed_overrides_reach_only_their_variant(compare):
    overrides = ["data.episodes=2", "dp_t:+model.overrides.n_layer=1", "kp_c:x=1", "data.root=C:/d"]
    assert compare.overrides_for("dp_t", overrides) == [
        "data.episodes=2",
        "+model.overrides.n_layer=1",
        "data.root=C:/d",
    ]
    assert compare.overrides_for("dp_c", overrides) == ["data.episodes=2", "data.root=C:/d"]


def _plan(compare, tmp_path, **changes):
    fields = {
        "variants": ("dp_c", "kp_t"),
        "seeds": (0, 1),
        "steps": 10,
        "preset": "cpu",
        "snapshots": 3,
        "top_k": 5,
        "evaluation": compare.EvaluationSettings(
            start_seed=100000, episodes=4, num_envs=25, max_steps=50
        ),
        "out": tmp_path,
    }
    return compare.ComparisonPlan(**{**fields, **changes})


def test_run_config_shares_data_seeds_budget_and_test_episodes(compare, tmp_path):
    plan = _plan(compare, tmp_path)
    cfg = compare.compose_run_config(plan, "kp_t", 1)
    assert (cfg.model.name, cfg.model.preset, cfg.seed, cfg.train.steps) == ("kp_t", "cpu", 1, 10)
    assert Path(cfg.run_dir) == tmp_path / "runs" / "kp_t" / "seed1"
    assert cfg.train.eval_interval == 4  # snapshots at steps 4, 8 and 10
    assert (cfg.eval.episodes, cfg.eval.start_seed, cfg.eval.num_envs, cfg.eval.max_steps) == (
        4,
        100000,
        4,
        50,
    )
    assert cfg.eval.during_training_episodes == 0


def test_processes_sharing_an_output_folder_add_up_their_wall_time(compare, tmp_path):
    # Two processes (e.g. --variants dp_c kp_c and --variants dp_t kp_t) start, both before the
    # other has written anything; each adds its own time when it ends.
    path = tmp_path / compare.WALL_TIME_FILE
    first = compare.WallClock(training=100.0, evaluation=10.0, sessions=1)
    second = compare.WallClock(training=50.0, evaluation=5.0, sessions=1)
    first.add_to(path)
    total = second.add_to(path)
    assert (total.training, total.evaluation, total.sessions) == (150.0, 15.0, 2)
    assert compare.WallClock.load(path) == total
    path.write_text("not json")
    with pytest.raises(ValueError, match="not a wall-time file"):
        first.add_to(path)
    assert path.read_text() == "not json"


def test_intermediate_snapshots_leave_out_the_final_step(compare, tmp_path):
    snapshots = tmp_path / "snapshots"
    snapshots.mkdir()
    for name in ("step_0000004.ckpt", "step_0000008.ckpt", "step_0000010.ckpt", "last.ckpt"):
        (snapshots / name).write_bytes(b"")
    found = compare.intermediate_snapshots(tmp_path, final_step=10, interval=4)
    assert [p.name for p in found] == ["step_0000004.ckpt", "step_0000008.ckpt"]


def test_intermediate_snapshots_follow_the_plan_not_the_folder(compare, tmp_path, capsys):
    # Trained with 5 snapshots (every 2 steps), compared with fewer: only the plan's steps.
    snapshots = tmp_path / "snapshots"
    snapshots.mkdir()
    for step in (2, 4, 6, 8, 10):
        (snapshots / f"step_{step:07d}.ckpt").write_bytes(b"")
    assert compare.intermediate_snapshots(tmp_path, final_step=10, interval=10) == []
    found = compare.intermediate_snapshots(tmp_path, final_step=10, interval=4)
    assert [p.name for p in found] == ["step_0000004.ckpt", "step_0000008.ckpt"]
    assert capsys.readouterr().out == ""
    assert compare.intermediate_snapshots(tmp_path, final_step=10, interval=5) == []
    assert "step(s) [5]" in capsys.readouterr().out  # trained with another spacing


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--seeds", "0", "0"], "seeds must be distinct"),
        (["--steps", "2", "--snapshots", "3"], "snapshots (3) must be <= steps (2)"),
        (["--variants", "dp_x"], "argument --variants: invalid choice: 'dp_x'"),
        (["--override", "train.stpes=3"], "stpes"),
        (["--episodes", "0"], "argument --episodes: expected an integer >= 1, got 0"),
        (["--table", "V"], "argument --table: invalid choice: 'V'"),
        (
            ["--table", "II", "--override", "env=KP/Kitchen-v0"],
            "paper Table II covers pusht tasks here, not KP/Kitchen-v0",
        ),
    ],
    ids=[
        "duplicate-seeds",
        "too-many-snapshots",
        "unknown-variant",
        "misspelled",
        "no-episodes",
        "unknown-table",
        "table-without-the-task",
    ],
)
def test_bad_input_exits_before_training(args, message, compare, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        compare.main([*args, "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_smoke_run_trains_evaluates_and_resumes_all_four_variants(tmp_path):
    from test_recipes import _write_synthetic_pusht_dataset

    data_root = tmp_path / "data"
    _write_synthetic_pusht_dataset(data_root)
    overrides = [
        f"data.root={data_root}",
        "data.generate=false",
        "policy.horizon=8",
        "policy.n_action_steps=4",
        "policy.num_inference_steps=2",
        "train.batch_size=8",
        "train.checkpoint_interval=2",
        "optim.warmup_steps=1",
    ]
    out = tmp_path / "out"
    command = [
        sys.executable,
        str(RECIPES / "compare.py"),
        *("--seeds", "0", "--steps", "4", "--snapshots", "2", "--episodes", "2"),
        *("--preset", "tiny"),
        *("--max-steps", "12", "--num-envs", "2", "--threads", "1", "--no-progress"),
        *("--out", str(out)),
        *(f"--override={item}" for item in overrides),
    ]
    env = {**os.environ, "KAN_POLICY_COMPILE": "0", "PYTHONUNBUFFERED": "1"}

    def run():
        return subprocess.run(
            command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900
        )

    result = run()
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    records = load_records_json(out / "results.json")
    checkpoints = {(r.variant, r.checkpoint_id) for r in records}
    assert checkpoints == {(m, c) for m in METHODS for c in ("last", "step_0000002")}
    assert len(records) == 2 * len(checkpoints)
    table = (out / "table.md").read_text()
    assert "| KP-C vs DP-C |" in table and "| KP-T vs DP-T |" in table
    assert "- Wall time:" in table and "1 session(s)" in table

    again = run()  # everything is done: nothing is trained or rolled out again
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stdout.count("2 of 2 episodes already in") == len(METHODS)
    assert "parameters" not in again.stdout  # the recipe's "<variant>: N parameters" line
    assert "2 session(s)" in (out / "table.md").read_text()
