"""The paper's Tables I-IV in `kan-policy compare`: task columns, units, bad input, reports."""

import dataclasses

import numpy as np
import pytest
from test_compare_recipe import METHODS, synthetic_records
from test_success_levels import kitchen_comparison_records

from kan_policy.agents.evaluation import comparison
from kan_policy.agents.evaluation.paper_tables import (
    PAPER_TABLES,
    paper_claims,
    paper_column,
    paper_columns,
)
from kan_policy.agents.evaluation.protocol import level_metric, relative_improvement
from kan_policy.envs import get_task, registered_tasks
from kan_policy.envs.task_registry import EXPERT_SOURCE

PUSH_CUP = "KP/RM65PushCup-v0"
RM65 = {PUSH_CUP: "Push Cup", "KP/RM65Sort-v0": "Sort", "KP/RM65Give-v0": "Give"}
PAIRS = (("KP-C", "DP-C"), ("KP-T", "DP-T"))


# --------------------------------------------------------------------------- the paper's data


def test_the_package_ships_the_paper_tables_i_to_iv():
    assert PAPER_TABLES == ("I", "II", "III", "IV")
    assert len(paper_columns("I")) == 11 and paper_columns("I")[-1] == "Kitchen (ph)"
    assert paper_columns("IV") == ("Push Cup", "Sort", "Give")
    assert paper_columns("II") == paper_columns("III") == ("Push-T (ph)",)
    for table in PAPER_TABLES:
        for name in paper_columns(table):
            assert set(paper_column(table, name).rows) >= {"DP-C", "KP-C"} or table != "I"
    with pytest.raises(ValueError, match="paper table must be one of"):
        paper_columns("V")
    with pytest.raises(ValueError, match="has no column 'Lift'"):
        paper_column("I", "Lift")


def test_a_paper_row_is_converted_to_our_units():
    # Table IV, Push Cup, DP-C: 44.4 %, 11.5 s, Cur 3.21 x 1e4 1/m, DSJ 27.9 x 1e16.
    push_cup = paper_column("IV", "Push Cup")
    assert (push_cup.cur_scale, push_cup.dsj_scale) == (1e4, 1e16)
    assert push_cup.rows["DP-C"] == pytest.approx(
        {"success": 44.4, "execution_time": 11.5, "curvature": 3.21e4, "dsj": 27.9e16}
    )
    # Push-T's Cur stays as printed (1/m, although Push-T is a pixel task): today's numbers.
    assert paper_column("I").rows["DP-C"] == pytest.approx(
        {"success": 76.7, "execution_time": 17.4, "curvature": 1.34, "dsj": 7.03e17}
    )
    assert paper_column("I", "Lift (mh)").cur_scale == 1.0
    # Kitchen: Succ-1..5 as our level metrics, no plain success.
    kitchen = paper_column("I", "Kitchen (ph)").rows["KP-C"]
    assert [kitchen[level_metric(k)] for k in range(1, 6)] == [100.0] * 4 + [61.3]
    assert "success" not in kitchen and kitchen["curvature"] == pytest.approx(250.0)
    assert paper_column("II").rows["BET"]["curvature"] == 1e5  # printed as is


def _average_success_ri(table, names):
    improvements = []
    for name in names:
        rows = paper_column(table, name).rows
        metric = "success" if "success" in rows["DP-C"] else level_metric(5)
        for kan, baseline in PAIRS:
            improvements.append(
                relative_improvement(
                    {name: rows[kan][metric]}, {name: rows[baseline][metric]}, higher_is_better=True
                ).percent
            )
    return float(np.mean(improvements))


def test_the_claims_are_the_averages_of_their_columns_over_tasks_and_pairs():
    # The paper's way: the mean over columns and KAN-vs-baseline pairs of each relative
    # improvement; the simulation claims leave Kitchen out, which has its own.
    simulation = [c for c in paper_columns("I") if c != "Kitchen (ph)"]
    assert _average_success_ri("I", simulation) == pytest.approx(
        paper_claims()["success"], abs=0.01
    )
    kitchen = paper_column("I", "Kitchen (ph)")
    assert _average_success_ri("I", [kitchen.name]) == pytest.approx(
        paper_claims(kitchen.claims_key)["success"], abs=0.1
    )
    real_world = paper_column("IV", "Sort").claims_key
    assert _average_success_ri("IV", paper_columns("IV")) == pytest.approx(
        paper_claims(real_world)["success"], abs=0.06
    )


# --------------------------------------------------------------------------- task columns


def test_every_declared_column_is_in_the_paper_data():
    for env_id in registered_tasks():
        for table, declared in get_task(env_id).paper_columns.items():
            names = declared.values() if isinstance(declared, dict) else [declared]
            for name in names:
                assert name in paper_columns(table), (env_id, table, name)


def test_tasks_declare_their_columns_and_the_source_picks_ph_or_mh():
    pusht = get_task("KP/PushTKeypoints-v0")
    assert [pusht.paper_column(t) for t in ("I", "II", "III", "IV")] == ["Push-T (ph)"] * 3 + [None]
    assert pusht.paper_column("I", "human") == "Push-T (ph)"  # any source
    lift = get_task("KP/Lift-v0")
    assert lift.paper_column("I") == "Lift (ph)" and lift.paper_column("I", "mh") == "Lift (mh)"
    assert lift.paper_column("I", "robomimic") is None
    assert get_task("KP/LiftAbs-v0").paper_column("I", "mh") == "Lift (mh)"
    assert get_task("KP/ToolHang-v0").paper_column("I", "robomimic") == "Tool hang (ph)"
    assert get_task("KP/Kitchen-v0").paper_columns == {"I": "Kitchen (ph)"}
    assert {env_id: get_task(env_id).paper_column("IV") for env_id in RM65} == RM65
    assert comparison.covered_tasks("IV") == {
        env_id: (name,) for env_id, name in sorted(RM65.items())
    }


@pytest.mark.parametrize(
    ("columns", "message"),
    [
        ({"I": {"ph": "Push-T (ph)"}}, "maps data sources of the task"),
        ({"I": {}}, "maps data sources of the task"),
        ({"I": ""}, "non-empty str"),
        ({"": "Push-T (ph)"}, "non-empty str"),
        ({"I": {EXPERT_SOURCE: 3}}, "non-empty str"),
        ({1: "Push-T (ph)"}, "non-empty str"),
        ("I", "must be a mapping"),
    ],
)
def test_bad_paper_columns_are_refused(columns, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(get_task("KP/PushT-v0"), paper_columns=columns)


def test_declared_columns_are_copied():
    columns = {"I": {EXPERT_SOURCE: "Push-T (ph)"}}
    spec = dataclasses.replace(get_task("KP/PushT-v0"), paper_columns=columns)
    columns["I"][EXPERT_SOURCE] = "changed"
    assert spec.paper_column("I") == "Push-T (ph)"


# --------------------------------------------------------------------------- the command


def test_table_iv_runs_table_i_rows_on_the_first_rm65_column_by_default(tmp_path):
    assert comparison.table_rows("IV") == ("dp_c", "kp_c", "dp_t", "kp_t")
    assert comparison.default_env("IV") == PUSH_CUP
    assert comparison.default_env("I") == "KP/PushTKeypoints-v0"  # the registry's default
    args = comparison.build_parser().parse_args(["--table", "IV", "--env", "KP/RM65Sort-v0"])
    assert (args.table, args.env) == ("IV", "KP/RM65Sort-v0")
    plan = comparison.ComparisonPlan(
        variants=("kp_c",),
        seeds=(0,),
        steps=4,
        preset="tiny",
        snapshots=2,
        top_k=1,
        evaluation=comparison.EvaluationSettings(start_seed=100000, episodes=2, max_steps=5),
        out=tmp_path,
        env="KP/RM65Sort-v0",
    )
    cfg = comparison.compose_run_config(plan, "kp_c", 0)
    assert cfg.env == "KP/RM65Sort-v0" and cfg.data.episodes == 600  # the task's defaults
    assert comparison.table_column("IV", cfg.env, cfg.data.source).name == "Sort"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--table", "IV", "--env", "KP/PushTKeypoints-v0"],
            "paper Table IV covers rm65 tasks here, not KP/PushTKeypoints-v0; it covers "
            "KP/RM65Give-v0, KP/RM65PushCup-v0, KP/RM65Sort-v0",
        ),
        (
            ["--table", "II", "--env", "KP/Lift-v0"],
            "paper Table II covers pusht tasks here, not KP/Lift-v0",
        ),
        (
            ["--table", "I", "--env", "KP/Lift-v0", "--override", "data.source=robomimic"],
            "no column of KP/Lift-v0 trained on 'robomimic' demonstrations; its columns of "
            "KP/Lift-v0: data.source=expert (Lift (ph)), data.source=mh (Lift (mh))",
        ),
        (["--table", "IV", "--env", "KP/Nowhere-v0"], "is not a registered task"),
        (["--table", "VI"], "argument --table: invalid choice: 'VI'"),
        (["--table", "IV", "--variants", "kp_x"], "argument --variants: invalid choice: 'kp_x'"),
        (["--env", "KP/Lift-v0", "--override", "env=KP/Can-v0"], "name the task once"),
    ],
    ids=[
        "iv-pusht",
        "ii-lift",
        "lift-imported",
        "unknown-env",
        "unknown-table",
        "unknown-variant",
        "env-twice",
    ],
)
def test_a_table_without_the_task_exits_before_training(args, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        comparison.main([*args, "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- reports


def _robot_records(task):
    """The Push-T synthetic records moved to a robot task: metres, 3-D paths."""
    records = []
    for record in synthetic_records():
        xy = record.positions / 1000.0
        positions = np.column_stack([xy, np.linspace(0.1, 0.2, len(xy))])
        records.append(dataclasses.replace(record, task=task, length_unit="m", positions=positions))
    return records


def _headline(text):
    return text.split("## Headline: top_k selection")[1].split("## Confidence intervals")[0]


def _row(headline, label):
    (row,) = [line for line in headline.splitlines() if f"| {label} |" in line]
    return [cell.strip() for cell in row.split("|")[1:-1]]


def test_an_rm65_report_has_the_paper_table_iv_beside_ours(tmp_path):
    text = comparison.write_comparison(
        _robot_records(PUSH_CUP), tmp_path, methods=METHODS, top_k=1, table="IV"
    )
    assert (tmp_path / "table.md").read_text() == text
    assert text.startswith(f"# {PUSH_CUP}: the KAN Policy paper's Table IV layout")
    headline = _headline(text)
    # Ours (success 50 %, 4 s, ...), then the paper's Push Cup row: 44.4 %, 11.5 s, Cur
    # 3.21 x 1e4 1/m, DSJ 27.9 x 1e16.
    assert _row(headline, "DP-C")[:3] == [PUSH_CUP, "DP-C", "50 ± 0"]
    assert _row(headline, "DP-C")[-4:] == ["44.4", "11.5", "3.21e+04", "2.79e+17"]
    assert "Cur (1/m) ↓" in headline and "Paper Cur" in headline
    # The paper's RI, KP-C vs DP-C success: (83.3 - 44.4) / 44.4 -> +87.6 %.
    assert _row(headline, "KP-C vs DP-C")[-4] == "+87.6 %"
    assert "Table IV (Push Cup)" in headline and "Cur in 1/m: the printed value x 10000" in headline
    assert "all tasks | average RI KP-C vs DP-C" in headline
    assert "KP-C vs DP-C, success +53.8 % (paper): ours" in text
    assert (
        "the paper's averages over its real-world tasks; here they are tested on Push Cup" in text
    )
    for figure in ("trajectories.png", "trajectories_3d.png", "metrics.png"):
        assert (tmp_path / figure).stat().st_size > 0


def test_a_kitchen_report_has_the_paper_succ_k_beside_ours():
    records = kitchen_comparison_records()
    results = comparison.protocol_results(records, top_k=2)
    text = comparison.render_report(results, records, ["DP-C", "KP-C"], [], top_k=2)
    headline = _headline(text)
    header = _row(headline, "Method")
    paper = header.index("Paper Succ-1")
    assert header[paper : paper + 5] == [f"Paper Succ-{k}" for k in range(1, 6)]
    # The paper's Kitchen DP-C: Succ-1..5 = 100, 100, 100, 99.3, 44 %; no plain success.
    dp_c = _row(headline, "DP-C")
    assert dp_c[paper : paper + 5] == ["100", "100", "100", "99.3", "44"]
    assert dp_c[header.index("Paper Success")] == "—"
    assert _row(headline, "KP-C vs DP-C")[paper + 4] == "+39.3 %"  # 61.3 vs 44
    assert "Table I (Kitchen)" in headline
    assert "success +50 % (paper)" in text and "Kitchen improvements (success: Succ-5)" in text


def test_the_source_picks_the_mh_column_and_a_task_off_the_table_gets_none():
    records = _robot_records("KP/Lift-v0")
    results = comparison.protocol_results(records, top_k=1)
    mh = comparison.render_report(results, records, METHODS, [], top_k=1, source="mh")
    # Lift (mh), DP-C: 100 %, 4.67 s, Cur 1.95 (printed in 1/m).
    assert _row(_headline(mh), "DP-C")[-4:-1] == ["100", "4.67", "1.95"]
    assert "Table I (Lift (mh))" in mh and "Cur as printed, in 1/m" in mh
    off = comparison.render_report(results, records, METHODS, [], top_k=1, table="IV")
    assert _row(_headline(off), "DP-C")[-4:] == ["—"] * 4
    assert "KP/Lift-v0: no column of paper Table IV for 'expert' demonstrations" in off


@pytest.mark.usefixtures("eager_kan", "single_thread")
def test_table_iv_trains_and_reports_give_end_to_end(tmp_path):
    # ~20 s: 2 collected demonstrations, 2 tiny training steps per variant, 2 test episodes.
    from kan_policy.agents import cli

    env_id, data, out = "KP/RM65Give-v0", tmp_path / "data", tmp_path / "out"
    collect = ["collect", "--env", env_id, "--episodes", "2", "--workers", "1", "--out", str(data)]
    assert cli.main(collect) == 0
    overrides = {
        **{"data.root": data, "data.episodes": 2, "data.generate": "false", "policy.horizon": 8},
        **{"policy.n_action_steps": 4, "policy.num_inference_steps": 2, "train.batch_size": 4},
        **{"logger.backend": "", "optim.warmup_steps": 1},
    }
    command = [
        *("compare", "--table", "IV", "--env", env_id, "--variants", "dp_c", "kp_c"),
        *("--seeds", "0", "--steps", "2", "--snapshots", "1", "--episodes", "2", "--top-k", "1"),
        *("--preset", "tiny", "--max-steps", "12", "--num-envs", "2", "--threads", "1"),
        *(
            "--no-progress",
            "--out",
            str(out),
            *(f"--override={k}={v}" for k, v in overrides.items()),
        ),
    ]
    assert cli.main(command) == 0
    text = (out / "table.md").read_text()
    assert text.startswith(f"# {env_id}: the KAN Policy paper's Table IV layout")
    # The paper's Give, DP-C: 50 %, 18.1 s, Cur 5.48 x 1e4 1/m, DSJ 6.27 x 1e16.
    assert _row(_headline(text), "DP-C")[-4:] == ["50", "18.1", "5.48e+04", "6.27e+16"]
    assert "Table IV (Give)" in text and "success +53.8 % (paper)" in text
