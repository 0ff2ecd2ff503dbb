"""recipes/evaluate.py: end to end as a subprocess on a tiny snapshot, resume, and bad input."""

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import pytest
import torch

from kan_policy.agents.diffusion_policy import DiffusionPolicy
from kan_policy.agents.evaluation.records import load_records_json, save_records_json
from kan_policy.agents.policy_checkpoint import save_policy_snapshot
from kan_policy.agents.policy_config import DiffusionPolicyConfig

REPO = Path(__file__).resolve().parents[1]
RECIPES = REPO / "recipes"
ENV_ID = "KP/PushTKeypoints-v0"
OBS_DIM = 20  # 9 keypoints (x, y) + agent (x, y), px
MAX_STEPS = 12  # 3 chunks of 4 actions: every episode is short
DT = 0.1  # s, Push-T control period
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def save_tiny_snapshot(
    path, denoiser="dp_c", env_id=ENV_ID, obs_dim=OBS_DIM, step=7, seed=3, init_seed=0
):
    """An untrained tiny policy with a fitted normalizer, saved as training runs save them."""
    config = DiffusionPolicyConfig(
        denoiser=denoiser,
        obs_dim=obs_dim,
        action_dim=2,
        horizon=8,
        n_action_steps=4,
        num_inference_steps=2,
        preset="tiny",
        env_id=env_id,
    )
    with torch.random.fork_rng():
        torch.manual_seed(init_seed)
        policy = DiffusionPolicy(config)
    generator = torch.Generator().manual_seed(seed)
    policy.fit_normalizer(
        torch.rand(64, obs_dim, generator=generator) * 512,
        torch.rand(64, 2, generator=generator) * 512,
    )
    return save_policy_snapshot(policy, path, info={"step": step, "train_seed": seed})


def run_evaluate_process(*args, cwd):
    env = {**os.environ, "KAN_POLICY_COMPILE": "0", "PYTHONUNBUFFERED": "1"}
    command = [sys.executable, str(RECIPES / "evaluate.py"), *map(str, args)]
    command += ["--threads", "1", "--no-progress", "--max-steps", str(MAX_STEPS)]
    return subprocess.run(
        command, cwd=cwd, env=env, capture_output=True, text=True, timeout=300, check=False
    )


@pytest.fixture
def evaluate_main(monkeypatch, single_thread):
    """``kan-policy evaluate`` in this process."""
    monkeypatch.setenv("KAN_POLICY_COMPILE", "0")
    from kan_policy.agents.evaluation import evaluate_command

    def main(*args):
        return evaluate_command.main(
            [*map(str, args), "--no-progress", "--max-steps", str(MAX_STEPS)]
        )

    return main


@pytest.fixture(scope="module")
def snapshot(tmp_path_factory):
    return save_tiny_snapshot(tmp_path_factory.mktemp("snapshots") / "tiny.ckpt")


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory, snapshot):
    """One subprocess run: 2 episodes, the first one filmed."""
    out = tmp_path_factory.mktemp("evaluation") / "out"
    result = run_evaluate_process(
        snapshot, "--episodes", 2, "--num-envs", 2, "--video", 1, "--out", out, cwd=out.parent
    )
    return result, out


def test_subprocess_writes_records_table_figures_and_videos(evaluated):
    result, out = evaluated
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    records = load_records_json(out / "results.json")
    assert [r.seed for r in records] == [100000, 100001]
    for record in records:
        assert (record.variant, record.checkpoint_id) == ("DP-C", "tiny")
        assert (record.checkpoint_step, record.training_seed, record.task) == (7, 3, ENV_ID)
        assert 1 <= record.steps <= MAX_STEPS
        assert record.execution_time == pytest.approx(record.steps * DT)
        assert record.positions.shape == (record.steps + 1, 2)
    assert len((out / "results.csv").read_text().strip().splitlines()) == 1 + len(records)
    table_rows = [line for line in result.stdout.splitlines() if line.startswith("| DP-C |")]
    assert table_rows == [table_rows[0]] and table_rows[0].startswith("| DP-C | tiny | 2 |")
    (summary,) = json.loads((out / "summary.json").read_text())
    success = 100.0 * sum(r.success for r in records) / len(records)
    assert summary["episodes"] == 2 and summary["success"] == pytest.approx(success)
    for figure in ("trajectories.png", "metrics.png"):
        assert (out / figure).read_bytes()[:8] == PNG_MAGIC
    assert sorted(p.name for p in (out / "videos").iterdir()) == ["episode_100000.mp4"]
    video = cv2.VideoCapture(str(out / "videos" / "episode_100000.mp4"))
    try:
        assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == records[0].steps
    finally:
        video.release()


def test_snapshot_of_another_env_is_refused(evaluate_main, tmp_path, capsys):
    path = save_tiny_snapshot(tmp_path / "state.ckpt", env_id="KP/PushT-v0", obs_dim=5)
    with pytest.raises(SystemExit) as exit_info:
        evaluate_main(path, "--env", ENV_ID, "--out", tmp_path / "out")
    assert exit_info.value.code == 2
    assert "trained for env 'KP/PushT-v0', not 'KP/PushTKeypoints-v0'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_resume_runs_only_the_missing_episode(evaluated, evaluate_main, snapshot, tmp_path, capsys):
    _, finished = evaluated
    out = tmp_path / "out"
    shutil.copytree(finished, out)
    first = load_records_json(out / "results.json")[0]
    # A marker no rollout produces: if the episode were rerun, its record would be replaced.
    marked = dataclasses.replace(first, inference_latency_ms=12345.0)
    save_records_json([marked], out / "results.json")

    assert evaluate_main(snapshot, "--episodes", 2, "--out", out) == 0

    assert "1 of 2 episodes already in" in capsys.readouterr().out
    records = load_records_json(out / "results.json")
    assert [r.seed for r in records] == [100000, 100001]
    assert records[0] == marked
    assert records[1].inference_latency_ms != 12345.0


def test_run_folder_means_its_last_snapshot(evaluate_main, snapshot, tmp_path):
    run_dir = tmp_path / "run"
    (run_dir / "snapshots").mkdir(parents=True)
    shutil.copy(snapshot, run_dir / "snapshots" / "last.ckpt")
    assert evaluate_main(run_dir, "--episodes", 1, "--out", tmp_path / "out") == 0
    (record,) = load_records_json(tmp_path / "out" / "results.json")
    assert record.checkpoint_id == "last" and record.seed == 100000


def test_two_checkpoints_side_by_side(evaluate_main, snapshot, tmp_path):
    other = save_tiny_snapshot(tmp_path / "transformer.ckpt", denoiser="dp_t", step=9, seed=1)
    out = tmp_path / "out"
    assert evaluate_main(snapshot, other, "--episodes", 1, "--video", 1, "--out", out) == 0
    records = load_records_json(out / "results.json")
    assert sorted((r.variant, r.checkpoint_id, r.checkpoint_step) for r in records) == [
        ("DP-C", "tiny", 7),
        ("DP-T", "transformer", 9),
    ]
    for variant in ("DP-C", "DP-T"):
        assert (out / "videos" / variant / "episode_100000.mp4").is_file()
    assert (out / "trajectories.png").read_bytes()[:8] == PNG_MAGIC


def test_interrupted_folder_of_another_file_is_refused(evaluated, evaluate_main, tmp_path, capsys):
    _, finished = evaluated
    out = tmp_path / "out"
    shutil.copytree(finished, out)
    before = (out / "results.json").read_bytes()
    # Same name, variant, step and seed as the evaluated snapshot, other weights.
    impostor = save_tiny_snapshot(tmp_path / "tiny.ckpt", init_seed=1)
    with pytest.raises(SystemExit) as exit_info:
        evaluate_main(impostor, "--episodes", 2, "--out", out)
    assert exit_info.value.code == 2
    assert "holds results of another file named DP-C/seed3/tiny" in capsys.readouterr().err
    assert (out / "results.json").read_bytes() == before


def test_compiled_sampling_is_recorded_and_not_mixed_with_eager(
    evaluated, evaluate_main, snapshot, tmp_path, capsys
):
    # KAN_POLICY_COMPILE=0 keeps this cheap: the flag is recorded whether or not it compiles.
    fresh = tmp_path / "fresh"
    assert evaluate_main(snapshot, "--episodes", 1, "--compile", "--out", fresh) == 0
    (entry,) = json.loads((fresh / "evaluation.json").read_text())["checkpoints"].values()
    assert entry["compiled_for_inference"] is True

    _, finished = evaluated  # eager episodes: latencies of compiled ones would not compare
    out = tmp_path / "out"
    shutil.copytree(finished, out)
    with pytest.raises(SystemExit) as exit_info:
        evaluate_main(snapshot, "--episodes", 3, "--compile", "--out", out)
    assert exit_info.value.code == 2
    assert "compiled_for_inference: None -> True" in capsys.readouterr().err


def _truncated(snapshot, tmp_path):
    data = Path(snapshot).read_bytes()
    path = tmp_path / "truncated.ckpt"
    path.write_bytes(data[: len(data) // 2])
    return path


def _garbage(snapshot, tmp_path):
    path = tmp_path / "garbage.ckpt"
    path.write_bytes(b"not a checkpoint")
    return path


def _unsupported_env(snapshot, tmp_path):
    return save_tiny_snapshot(tmp_path / "other.ckpt", env_id="KP/Unregistered-v0")


def _wrong_obs_size(snapshot, tmp_path):
    return save_tiny_snapshot(tmp_path / "sizes.ckpt", env_id="KP/PushT-v0", obs_dim=OBS_DIM)


@pytest.mark.parametrize(
    ("make_checkpoint", "message"),
    [
        (_truncated, "truncated.ckpt"),
        (_garbage, "not a readable kan-policy policy snapshot"),
        (lambda s, t: t / "missing.ckpt", "checkpoint not found"),
        (lambda s, t: t, "without snapshots/last.ckpt"),
        (
            _unsupported_env,
            "trained for env 'KP/Unregistered-v0': env_id 'KP/Unregistered-v0' is not a registered",
        ),
        (_wrong_obs_size, "obs/action sizes (20, 2) but KP/PushT-v0 has (5, 2)"),
    ],
    ids=["truncated", "garbage", "missing", "folder-without-snapshot", "other-env", "obs-size"],
)
def test_bad_checkpoint_exits_with_a_clear_message(
    make_checkpoint, message, evaluate_main, snapshot, tmp_path, capsys
):
    path = make_checkpoint(snapshot, tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        evaluate_main(path, "--out", tmp_path / "out")
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out" / "results.json").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--episodes", "0"], "argument --episodes: expected an integer >= 1, got 0"),
        (["--episodes", "ten"], "argument --episodes: expected an integer, got 'ten'"),
        (["--start-seed", "-5"], "argument --start-seed: expected an integer >= 0, got -5"),
        (["--episodes", "2", "--video", "3"], "video_episodes (3) must be <= episodes (2)"),
        (["--inference-steps", "1000"], "num_inference_steps must be in [1, num_train_timesteps"),
    ],
    ids=["zero-episodes", "not-a-number", "negative-seed", "video-beyond-episodes", "k-too-big"],
)
def test_nonsense_settings_exit_with_a_clear_message(
    args, message, evaluate_main, snapshot, tmp_path, capsys
):
    with pytest.raises(SystemExit) as exit_info:
        evaluate_main(snapshot, *args, "--out", tmp_path / "out")
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_same_file_twice_and_corrupt_results_are_refused(evaluate_main, snapshot, tmp_path, capsys):
    with pytest.raises(SystemExit):
        evaluate_main(snapshot, snapshot, "--out", tmp_path / "out")
    assert "the two checkpoints are the same file" in capsys.readouterr().err
    out = tmp_path / "corrupt"
    out.mkdir()
    (out / "results.json").write_text("{")
    with pytest.raises(SystemExit) as exit_info:
        evaluate_main(snapshot, "--out", out)
    assert exit_info.value.code == 2
    assert "results.json: not a valid JSON records file" in capsys.readouterr().err
