"""Episode records: construction, validation, JSON/CSV round trips and metric recomputation."""

import dataclasses
import json
import math

import numpy as np
import pytest

from kan_policy.agents.evaluation import metrics as m
from kan_policy.agents.evaluation.records import (
    EpisodeRecord,
    build_task_episode_record,
    load_records_csv,
    load_records_json,
    recompute_metrics,
    save_records_csv,
    save_records_json,
)
from kan_policy.envs import get_task

PUSHT = get_task("KP/PushT-v0")
PUSHT_SETTINGS = m.task_metric_settings(PUSHT)


def pusht_record(seed: int = 100000, coverage=(0.1, 0.5, 0.97), still: bool = False, **overrides):
    theta = np.linspace(0.0, np.pi, 40)
    positions = np.stack([256 + 100 * np.cos(theta), 256 + 100 * np.sin(theta)], axis=1)
    if still:
        positions = np.full((40, 2), 256.0)
    fields = dict(
        positions=positions,
        steps=39,
        info={"coverage": np.array(coverage)},
        seed=seed,
        inference_latency_ms=12.5,
        checkpoint_id="epoch=0050",
        checkpoint_step=50,
        training_seed=42,
        variant="KP-C",
        task="PushT",
    )
    fields.update(overrides)
    return build_task_episode_record(PUSHT, **fields)


def test_build_derives_outcome_and_metrics():
    record = pusht_record(coverage=(0.1, 0.5, 0.76))
    assert record.success is False
    assert record.score == pytest.approx(0.8)
    assert record.progress_max == pytest.approx(0.76)
    assert record.execution_time == pytest.approx(3.9)
    expected = m.trajectory_metrics(record.positions, 0.1, PUSHT_SETTINGS)
    assert record.curvature == expected["curvature"].value
    assert record.curvature_gated == expected["curvature_gated"].value
    assert record.curvature_arc_weighted == expected["curvature_arc_weighted"].value
    assert record.dsj == expected["dsj"].value
    assert record.log10_dsj == pytest.approx(math.log10(record.dsj))
    assert record.length_unit == "px" and math.isnan(record.smoothing_sigma)
    assert pusht_record(coverage=(0.2, 0.96)).success is True


def test_positions_are_copied_and_read_only():
    positions = np.zeros((5, 2)) + np.arange(5)[:, None]
    record = dataclasses.replace(pusht_record(), positions=positions)
    positions[0, 0] = 99.0
    assert record.positions[0, 0] == 0.0
    with pytest.raises(ValueError):
        record.positions[0, 0] = 1.0


def test_json_round_trip_keeps_nan_and_positions(tmp_path):
    records = [pusht_record(100000), pusht_record(100001, still=True)]
    assert math.isnan(records[1].curvature) and math.isnan(records[1].dsj)
    path = save_records_json(records, tmp_path / "sub" / "records.json")

    def reject(constant):
        raise AssertionError(f"non-standard JSON constant {constant}")

    json.loads(path.read_text(), parse_constant=reject)  # strict JSON: NaN stored as null
    loaded = load_records_json(path)
    assert loaded == records
    np.testing.assert_array_equal(loaded[0].positions, records[0].positions)


def test_csv_round_trip_keeps_scalars(tmp_path):
    records = [pusht_record(100000), pusht_record(100001, still=True, coverage=(0.3,))]
    loaded = load_records_csv(save_records_csv(records, tmp_path / "records.csv"))
    assert loaded == [dataclasses.replace(r, positions=None) for r in records]
    assert all(r.positions is None for r in loaded)
    header = (tmp_path / "records.csv").read_text().splitlines()[0]
    assert "log10_dsj" in header and "positions" not in header


def test_missing_and_corrupt_files(tmp_path):
    for loader in (load_records_json, load_records_csv):
        with pytest.raises(FileNotFoundError, match="nope"):
            loader(tmp_path / "nope")
    garbage = tmp_path / "garbage.json"
    garbage.write_text("{not json")
    with pytest.raises(ValueError, match=r"garbage\.json"):
        load_records_json(garbage)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"format": "something-else", "records": []}))
    with pytest.raises(ValueError, match=r"other\.json"):
        load_records_json(other)
    path = save_records_json([pusht_record()], tmp_path / "records.json")
    payload = json.loads(path.read_text())
    del payload["records"][0]["dsj"]
    path.write_text(json.dumps(payload))
    with pytest.raises(ValueError, match=r"records.json: record 0.*dsj"):
        load_records_json(path)
    payload["records"][0]["dsj"] = 1.0
    payload["records"][0]["positions"] = [[1.0, 2.0, 3.0, 4.0]]
    path.write_text(json.dumps(payload))
    with pytest.raises(ValueError, match="positions"):
        load_records_json(path)


def test_corrupt_csv(tmp_path):
    bad_header = tmp_path / "bad.csv"
    bad_header.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match=r"bad\.csv.*missing columns"):
        load_records_csv(bad_header)
    path = save_records_csv([pusht_record(), pusht_record(100001)], tmp_path / "r.csv")
    lines = path.read_text().splitlines()
    columns = lines[0].split(",")
    cells = lines[2].split(",")
    cells[columns.index("steps")] = "many"
    path.write_text("\n".join([*lines[:2], ",".join(cells)]) + "\n")
    with pytest.raises(ValueError, match=r"r\.csv: row 3.*steps"):
        load_records_csv(path)


def test_recompute_metrics_from_positions():
    record = pusht_record()
    assert recompute_metrics(record) == record
    stricter = m.TrajectoryMetricSettings("px", speed_epsilon=50.0, min_speed=1000.0)
    changed = recompute_metrics(record, stricter)
    assert changed.speed_epsilon == 50.0 and changed.min_speed == 1000.0
    assert changed.curvature < record.curvature
    assert math.isnan(changed.curvature_gated)
    assert changed.dsj == record.dsj and changed.success == record.success
    with pytest.raises(ValueError, match="positions"):
        recompute_metrics(dataclasses.replace(record, positions=None))
    with pytest.raises(ValueError, match="length_unit"):
        recompute_metrics(record, m.ROBOT_METRIC_SETTINGS)


@pytest.mark.parametrize(
    ("field", "value", "error"),
    [
        ("success", 1, TypeError),
        ("score", 1.5, ValueError),
        ("progress_max", -0.1, ValueError),
        ("dsj", math.inf, ValueError),
        ("steps", -3, ValueError),
        ("seed", 1.0, TypeError),
        ("dt", 0.0, ValueError),
        ("variant", "", TypeError),
        ("positions", np.zeros((4, 5)), ValueError),
    ],
)
def test_validation(field, value, error):
    with pytest.raises(error, match=field):
        dataclasses.replace(pusht_record(), **{field: value})


def test_save_rejects_non_records(tmp_path):
    with pytest.raises(TypeError, match="EpisodeRecord"):
        save_records_json([{"seed": 1}], tmp_path / "x.json")
    assert isinstance(pusht_record(), EpisodeRecord)


def test_records_written_before_the_rename_load_their_coverage_as_progress(tmp_path):
    path = save_records_json([pusht_record()], tmp_path / "records.json")
    payload = json.loads(path.read_text())
    for entry in payload["records"]:
        entry["coverage_max"] = entry.pop("progress_max")
    path.write_text(json.dumps(payload))
    (loaded,) = load_records_json(path)
    assert loaded.progress_max == pytest.approx(pusht_record().progress_max)


# --- several end effectors (two arms) -------------------------------------------------------------
TRANSPORT = get_task("KP/Transport-v0")


def two_arm_record(still_arm: int | None = None, **overrides) -> EpisodeRecord:
    t = np.linspace(0.0, 2.0, 41)[:, None]
    arm0 = np.hstack([0.1 * np.cos(t), 0.1 * np.sin(t), 1.0 + 0.01 * t])
    arm1 = np.hstack([0.2 * t, 0.05 * t**2, np.ones_like(t)])
    if still_arm is not None:
        (arm0, arm1)[still_arm][:] = 0.5
    fields = dict(
        positions=np.stack([arm0, arm1], axis=1),
        steps=40,
        info={"is_success": np.eye(40, dtype=bool)[-1]},
        seed=100000,
        inference_latency_ms=3.0,
        checkpoint_id="last",
        checkpoint_step=1,
        training_seed=0,
        variant="KP-C",
        task=TRANSPORT.env_id,
    )
    fields.update(overrides)
    return build_task_episode_record(TRANSPORT, **fields)


def test_two_arm_metrics_are_the_mean_over_the_arms_and_kept_per_arm():
    record = two_arm_record()
    settings = m.task_metric_settings(TRANSPORT)
    per_arm = [m.trajectory_metrics(record.positions[:, a], 0.05, settings) for a in (0, 1)]
    assert record.success and TRANSPORT.end_effector_count == 2
    for name in ("curvature", "curvature_gated", "curvature_arc_weighted", "dsj"):
        values = tuple(p[name].value for p in per_arm)
        assert record.path_metrics[name] == values
        assert getattr(record, name) == pytest.approx(np.mean(values))
    assert record.curvature != pytest.approx(per_arm[0]["curvature"].value)
    combined = m.trajectory_metrics(record.positions, 0.05, settings)["dsj"]
    assert combined.settings["paths"] == 2 and combined.n_samples == 2 * per_arm[0]["dsj"].n_samples


def test_an_arm_without_a_defined_value_leaves_the_other_arms():
    record = two_arm_record(still_arm=1)
    assert math.isnan(record.path_metrics["curvature"][1])
    assert record.curvature == record.path_metrics["curvature"][0]
    both_still = two_arm_record(positions=np.full((41, 2, 3), 0.5))
    assert math.isnan(both_still.curvature) and math.isnan(both_still.dsj)


def test_one_arm_records_have_no_path_metrics_and_unchanged_files(tmp_path):
    record = pusht_record()
    assert record.path_metrics is None
    saved = json.loads(save_records_json([record], tmp_path / "r.json").read_text())
    assert "path_metrics" not in saved["records"][0]


def test_two_arm_records_round_trip_and_recompute(tmp_path):
    records = [two_arm_record(), two_arm_record(still_arm=0, seed=100001)]
    loaded = load_records_json(save_records_json(records, tmp_path / "r.json"))
    assert loaded == records and loaded[0].positions.shape == (41, 2, 3)
    assert math.isnan(loaded[1].path_metrics["dsj"][0])
    from_csv = load_records_csv(save_records_csv(records, tmp_path / "r.csv"))
    assert from_csv[0].path_metrics is None and from_csv[0].curvature == records[0].curvature
    assert recompute_metrics(loaded[0]) == records[0]
    looser = m.TrajectoryMetricSettings("m", speed_epsilon=0.05, min_speed=0.01)
    changed = recompute_metrics(loaded[0], looser)
    assert changed.path_metrics["curvature"] != records[0].path_metrics["curvature"]
    assert changed.curvature == pytest.approx(np.mean(changed.path_metrics["curvature"]))


def test_path_metrics_must_match_the_paths():
    with pytest.raises(ValueError, match="once per end-effector path"):
        dataclasses.replace(two_arm_record(), path_metrics={"curvature": (1.0, 2.0, 3.0)})
    with pytest.raises(ValueError, match=r"\(N, E, 2\|3\)"):
        dataclasses.replace(two_arm_record(), positions=np.zeros((5, 2, 4)))


def test_rollout_records_of_a_two_arm_task_keep_both_paths():
    # The rollout's (env, time, arm, xyz) end-effector entries become one record per env.
    import torch
    from tensordict import TensorDict

    from kan_policy.agents.evaluation.rollout import EpisodeLabels, _round_records

    class _Timer:
        def median_ms(self):
            return 1.0

    n, steps = 2, 6
    eef = torch.tensor(two_arm_record().positions[: steps + 1]).expand(n, -1, -1, -1)
    done = torch.zeros(n, steps, 1, dtype=torch.bool)
    done[0, 3] = True  # env 0 ends after 4 steps, env 1 runs to the cap
    info = {f.key: torch.zeros(n, steps, *f.shape) for f in TRANSPORT.info_fields}
    info["eef_pos"] = eef[:, 1:].clone()
    info["is_success"] = done[..., 0].clone()
    rollout = TensorDict(
        {"eef_pos": eef[:, :-1].clone(), "next": {"done": done, **info}}, batch_size=[n, steps]
    )
    records = _round_records(
        rollout, [7, 8], task=TRANSPORT, labels=EpisodeLabels(), timer=_Timer()
    )
    assert [r.steps for r in records] == [4, 6] and [r.success for r in records] == [True, False]
    assert records[0].positions.shape == (5, 2, 3) and records[1].positions.shape == (7, 2, 3)
    expected = two_arm_record(positions=records[1].positions, steps=6, seed=8)
    assert records[1].path_metrics == expected.path_metrics
