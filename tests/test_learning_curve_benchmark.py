"""recipes/benchmarks/learning_curve.py: snapshots evaluated on validation seeds, resumable."""

import csv
import os
import subprocess
import sys
from pathlib import Path

from test_recipes import TINY_RUN, _write_synthetic_pusht_dataset

from kan_policy.agents.training.config_schema import EvalConfig

SCRIPT = Path(__file__).resolve().parents[1] / "recipes" / "benchmarks" / "learning_curve.py"


def test_curve_rows_per_snapshot_on_validation_seeds_and_a_rerun_trains_nothing(tmp_path):
    data_root = tmp_path / "data"
    _write_synthetic_pusht_dataset(data_root)
    out = tmp_path / "curve"
    command = [
        sys.executable,
        str(SCRIPT),
        *("--variants", "dp_c", "--snapshots", "2", "--episodes", "2", "--num-envs", "2"),
        *("--threads", "1", "--no-progress", "--label", "tiny", "--out", str(out)),
        *(
            f"--override={item}"
            for item in [f"data.root={data_root}", "data.generate=false", *TINY_RUN]
        ),
    ]
    env = {**os.environ, "KAN_POLICY_COMPILE": "0"}

    def run():
        result = subprocess.run(
            command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
        )
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
        return result

    first = run()
    assert "parameters" in first.stdout  # the recipe trained
    with (out / "learning_curve.csv").open(newline="") as file:
        rows = list(csv.DictReader(file))
    validation = EvalConfig().validation_start_seed
    assert [int(r["step"]) for r in rows] == [2, 4]
    assert {r["variant"] for r in rows} == {"DP-C (tiny)"}
    assert {r["seeds"] for r in rows} == {f"{validation}-{validation + 1}"}
    assert all(float(r["score"]) >= 0.0 and r["train_minutes"] != "" for r in rows)
    assert (out / "runs" / "dp_c" / "seed0" / "eval" / "results.json").exists()  # compare layout
    assert (out / "learning_curve.png").stat().st_size > 0

    again = run()  # trained and evaluated already: nothing runs again
    assert "parameters" not in again.stdout
    with (out / "learning_curve.csv").open(newline="") as file:
        assert list(csv.DictReader(file)) == rows
