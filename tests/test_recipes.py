"""The offline recipes as a user runs them: subprocesses with tiny overrides, and their errors."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from torchrl.checkpoint import Checkpoint, resolve_checkpoint_path

from kan_policy.agents.policy_checkpoint import load_policy_snapshot
from kan_policy.envs import get_task
from kan_policy.envs.dataset_catalog import dataset_name
from kan_policy.envs.demo_dataset import DatasetLayout, concat_episodes, write_dataset

REPO = Path(__file__).resolve().parents[1]
RECIPES = REPO / "recipes"
ENV_ID = "KP/PushTKeypoints-v0"  # the recipes' default env
OBS_DIM = 20  # 9 keypoints (x, y) + agent (x, y), px


def _write_synthetic_pusht_dataset(root, n_episodes=3, length=40, seed=0, metadata_fields=()):
    """A dataset in the on-disk format of the expert demos (no simulation: milliseconds)."""
    rng = np.random.default_rng(seed)
    episodes = []
    for _ in range(n_episodes):
        walk = 256 + np.cumsum(rng.normal(0, 4, size=(length + 1, OBS_DIM)), axis=0)
        episodes.append(
            {
                "observation": walk[:-1],
                "next.observation": walk[1:],
                "action": walk[1:, -2:],
                "state": np.concatenate([walk[:-1, -2:], walk[:-1, :2], np.zeros((length, 1))], 1),
                "next.reward": np.zeros((length, 1)),
                "next.terminated": np.zeros((length, 1), dtype=bool),
                "next.truncated": np.zeros((length, 1), dtype=bool),
                "next.coverage": np.zeros(length),
                "next.is_success": np.zeros(length, dtype=bool),
                "next.agent_pos": walk[1:, -2:],
            }
        )
    assert set(episodes[0]) == set(DatasetLayout.of_task(get_task(ENV_ID)).episode_columns())
    metadata = {"env_id": ENV_ID, "source": "expert", **dict(metadata_fields)}
    write_dataset(concat_episodes(episodes), metadata, Path(root) / dataset_name(ENV_ID))


#: Hydra overrides of a recipe run that takes seconds (tiny model, 4 steps, 2 short episodes).
TINY_RUN = (
    "policy.horizon=8",
    "policy.n_action_steps=4",
    "policy.num_inference_steps=2",
    "train.steps=4",
    "train.batch_size=8",
    "train.checkpoint_interval=2",
    "train.progress_bar=false",
    "optim.warmup_steps=1",
    "eval.episodes=2",
    "eval.num_envs=2",
    "eval.max_steps=20",
    "eval.during_training_episodes=0",
    "model.preset=tiny",
)


def _recipe_command(variant, run_dir, data_root, *extra):
    return [
        sys.executable,
        str(RECIPES / f"{variant}_offline.py"),
        f"run_dir={run_dir}",
        f"data.root={data_root}",
        "data.generate=false",
        "threads=1",
        "processes=1",
        *TINY_RUN,
        *extra,
    ]


def _run(command, cwd, timeout=300):
    env = {**os.environ, "KAN_POLICY_COMPILE": "0", "PYTHONUNBUFFERED": "1"}
    return subprocess.run(
        command, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("datasets")
    _write_synthetic_pusht_dataset(root)
    return root


@pytest.fixture(scope="module")
def kp_c_run(tmp_path_factory, data_root):
    run_dir = tmp_path_factory.mktemp("kp_c_run")
    result = _run(_recipe_command("kp_c", run_dir, data_root), cwd=run_dir)
    return result, run_dir


def _assert_trained_and_evaluated(result, run_dir, variant, label):
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert f"{label} (tiny):" in result.stdout and "parameters" in result.stdout
    records = json.loads((run_dir / "eval" / "results.json").read_text())["records"]
    assert [r["seed"] for r in records] == [100000, 100001]
    assert (run_dir / "checkpoints" / "checkpoint-000000000004").is_dir()
    policy, metadata = load_policy_snapshot(
        run_dir / "snapshots" / "last.ckpt", expected_env_id=ENV_ID, expected_variant=variant
    )
    assert metadata["info"]["step"] == 4
    assert policy.config.horizon == 8


def test_kp_c_recipe_trains_evaluates_and_checkpoints(kp_c_run):
    result, run_dir = kp_c_run
    _assert_trained_and_evaluated(result, run_dir, "kp_c", "KP-C")
    assert (run_dir / "eval" / "summary.json").is_file()


def test_snapshot_of_another_variant_is_refused(kp_c_run):
    _, run_dir = kp_c_run
    with pytest.raises(ValueError, match="holds variant 'kp_c', not 'dp_c'"):
        load_policy_snapshot(run_dir / "snapshots" / "last.ckpt", expected_variant="dp_c")


def test_corrupt_snapshot_fails_with_a_clear_message(kp_c_run, tmp_path):
    _, run_dir = kp_c_run
    truncated = tmp_path / "truncated.ckpt"
    data = (run_dir / "snapshots" / "last.ckpt").read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"truncated\.ckpt"):
        load_policy_snapshot(truncated)
    garbage = tmp_path / "garbage.ckpt"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable kan-policy policy snapshot"):
        load_policy_snapshot(garbage)


def test_other_variant_in_a_used_run_dir_fails_before_training(kp_c_run, data_root, tmp_path):
    _, kp_c_dir = kp_c_run
    run_dir = tmp_path / "run"
    shutil.copytree(kp_c_dir / "checkpoints", run_dir / "checkpoints")
    result = _run(_recipe_command("dp_c", run_dir, data_root), cwd=tmp_path)
    assert result.returncode != 0
    assert "different config" in result.stderr and "'model'" in result.stderr, result.stderr[-2000:]
    assert not (run_dir / "snapshots").exists()


def test_misspelled_key_fails_fast(tmp_path):
    command = [sys.executable, str(RECIPES / "kp_c_offline.py"), "train.stpes=4"]
    result = _run(command, cwd=tmp_path, timeout=120)
    assert result.returncode != 0
    assert "stpes" in result.stderr, result.stderr[-2000:]
    assert not any(tmp_path.iterdir())  # nothing was written


@pytest.mark.slow
@pytest.mark.parametrize(
    ("variant", "label"), [("dp_c", "DP-C"), ("kp_t", "KP-T"), ("dp_t", "DP-T")]
)
def test_other_recipes_train_evaluate_and_checkpoint(variant, label, data_root, tmp_path):
    result = _run(_recipe_command(variant, tmp_path, data_root), cwd=tmp_path)
    _assert_trained_and_evaluated(result, tmp_path, variant, label)


@pytest.mark.slow
def test_kp_c_recipe_under_torchrun_with_two_processes(data_root, tmp_path):
    command = _recipe_command("kp_c", tmp_path, data_root)
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2"]
    result = _run([*torchrun, *command[1:]], cwd=tmp_path)
    _assert_trained_and_evaluated(result, tmp_path, "kp_c", "KP-C")


def test_kp_c_recipe_starts_two_data_parallel_ranks_itself(data_root, tmp_path):
    command = [c for c in _recipe_command("kp_c", tmp_path, data_root) if c != "processes=1"]
    result = _run([*command, "processes=2"], cwd=tmp_path)
    _assert_trained_and_evaluated(result, tmp_path, "kp_c", "KP-C")
    assert result.stdout.count("KP-C (tiny):") == 1  # rank 0 alone reports
    manifest = Checkpoint.manifest(resolve_checkpoint_path(tmp_path / "checkpoints"))
    assert manifest["metadata"]["kan_policy_run"]["world_size"] == 2


def test_batch_not_divisible_by_processes_fails_before_anything_runs(data_root, tmp_path):
    command = _recipe_command("kp_c", tmp_path / "run", data_root)
    result = _run([*command, "processes=3"], cwd=tmp_path, timeout=120)
    assert result.returncode != 0
    assert "divisible by processes=3" in result.stderr, result.stderr[-2000:]
    assert not (tmp_path / "run").exists()


def test_dataset_of_an_older_expert_or_collection_env_is_refused(tmp_path):
    # E.g. demonstrations collected before the task's collection env changed: same episodes
    # and seed, other recorded settings. Training on them must be asked for explicitly.
    from omegaconf import OmegaConf

    from kan_policy.agents.training.run_setup import check_demonstrations_match
    from kan_policy.envs.demo_collection import default_collection_identity

    cfg = OmegaConf.create({"env": ENV_ID, "data": {"episodes": 3, "collect_seed": 0}})
    current = default_collection_identity(ENV_ID, 0)
    metadata = {"source": "expert", "n_episodes": 3, "seed": 0, "collection": current}
    check_demonstrations_match(metadata, cfg, tmp_path / "d")  # today's settings: accepted
    stale = {**current, "env_kwargs": {}, "policy_version": "1"}
    with pytest.raises(ValueError, match="expert or its collection env changed") as err:
        check_demonstrations_match({**metadata, "collection": stale}, cfg, tmp_path / "d")
    assert "--overwrite" in str(err.value) and f"data.path={tmp_path / 'd'}" in str(err.value)


def test_dataset_of_other_collection_settings_fails_before_anything_runs(tmp_path):
    # As left by an earlier collection of 3 episodes with seed 0; the config asks for 7.
    _write_synthetic_pusht_dataset(tmp_path / "data", metadata_fields={"seed": 0})
    command = [*_recipe_command("kp_c", tmp_path / "run", tmp_path / "data"), "data.episodes=7"]
    result = _run(command, cwd=tmp_path, timeout=120)
    assert result.returncode != 0
    assert "holds 3 expert episodes collected with seed 0" in result.stderr, result.stderr[-2000:]
    assert "data.episodes=3 data.collect_seed=0" in result.stderr
    assert "--episodes 7 --seed 0" in result.stderr and "--overwrite" in result.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_ctrl_c_stops_both_ranks_at_one_step_and_the_run_resumes(data_root, tmp_path):
    command = [c for c in _recipe_command("kp_c", tmp_path, data_root) if c != "processes=1"]
    command = [c for c in command if not c.startswith(("train.steps=", "train.checkpoint_"))]
    command += ["processes=2", "train.steps=3000", "train.checkpoint_interval=100000"]
    env = {**os.environ, "KAN_POLICY_COMPILE": "0", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        command,
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        for line in proc.stdout:  # wait until training is under way
            if "parameters" in line:
                break
        time.sleep(3.0)
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
        output = proc.communicate(timeout=120)[0]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, output[-3000:]
    assert "stopped at step" in output, output[-3000:]
    step = int(output.split("stopped at step ")[1].split(";")[0])
    assert 0 < step < 3000
    # Rank 0's final checkpoint is at the step both ranks stopped after; the rerun resumes there.
    resumed = _run(command, cwd=tmp_path, timeout=600)
    assert f"at step {step}" in resumed.stdout, resumed.stdout[-3000:] + resumed.stderr[-3000:]
    _, metadata = load_policy_snapshot(tmp_path / "snapshots" / "last.ckpt")
    assert metadata["info"]["step"] == 3000


@pytest.mark.slow
def test_kp_c_recipe_generates_missing_demonstrations(tmp_path):
    command = _recipe_command("kp_c", tmp_path / "run", tmp_path / "data")
    command = [c for c in command if c != "data.generate=false"]
    result = _run([*command, "data.episodes=1", "data.workers=1"], cwd=tmp_path)
    _assert_trained_and_evaluated(result, tmp_path / "run", "kp_c", "KP-C")
    assert (tmp_path / "data" / dataset_name(ENV_ID) / "metadata.json").is_file()
