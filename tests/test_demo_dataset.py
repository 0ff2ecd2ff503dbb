"""Dataset format, TorchRL loader, and the resumable/deterministic collection machinery."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.data.datasets import load_dataset

import kan_policy.envs  # noqa: F401
from kan_policy.envs import demo_collection
from kan_policy.envs.dataset_catalog import (
    dataset_name,
    default_dataset_root,
    parse_dataset_name,
    register_kp_datasets,
)
from kan_policy.envs.demo_collection import PolicySpec, attempt_seed, collect_demos
from kan_policy.envs.demo_dataset import CorruptDatasetError, read_dataset
from kan_policy.envs.task_registry import (
    EpisodeOutcome,
    InfoField,
    LayoutField,
    TaskSpec,
    register_task,
    registered_tasks,
)

register_kp_datasets()

TOY_ID = "test_demo_dataset:KPTest/Toy-v0"


class ToyEnv(gym.Env):
    """Fast stand-in env: the agent walks to its target; success after ``3 + seed % 4`` steps,
    except for seeds divisible by 3, which never succeed (TimeLimit 8 truncates them)."""

    observation_space = gym.spaces.Box(-1e3, 1e3, (5,), np.float64)
    action_space = gym.spaces.Box(0, 512, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._goal_steps = 3 + seed % 4 if seed % 3 else 10**9
        self._t = 0
        self._agent = self.np_random.uniform(0, 512, 2)
        self._block = self.np_random.uniform(0, 512, 3)
        return self._obs(), self._info()

    def step(self, action):
        self._t += 1
        self._agent = 0.5 * self._agent + 0.5 * np.asarray(action, dtype=np.float64)
        success = self._t >= self._goal_steps
        return self._obs(), float(success), success, False, self._info(success)

    def _obs(self):
        return np.concatenate([self._agent, self._block])

    def _info(self, success=False):
        return {
            "agent_pos": self._agent.copy(),
            "block_pose": self._block.copy(),
            "coverage": np.float64(1.0 if success else 0.1),
            "is_success": np.bool_(success),
        }


def toy_outcome(info):
    return EpisodeOutcome(success=bool(info["is_success"][-1]), score=float(info["coverage"].max()))


if "KPTest/Toy-v0" not in registered_tasks():
    register_task(
        TaskSpec(
            env_id="KPTest/Toy-v0",
            entry_point=ToyEnv,
            family="toy",
            dataset_name="toy",
            control_dt=0.1,
            max_episode_steps=8,
            test_start_seed=0,
            test_episodes=2,
            observation=(LayoutField("agent", 2, "px"), LayoutField("block", 3, "px")),
            action=(LayoutField("target", 2, "px"),),
            info_fields=(
                InfoField("coverage", (), "float64"),
                InfoField("is_success", (), "bool"),
                InfoField("agent_pos", (2,), "float64", "px"),
                InfoField("block_pose", (3,), "float64"),
            ),
            state_keys=("agent_pos", "block_pose"),
            demo_info_keys=("coverage", "is_success", "agent_pos"),
            outcome=toy_outcome,
            end_effector_key="agent_pos",
            length_unit="px",
            speed_epsilon=2.0,
            min_speed=10.0,
        )
    )


class ToyPolicy:
    """Seeded random targets (stand-in for the expert)."""

    def __init__(self, seed: int):
        self._rng = np.random.default_rng(seed)

    def reset(self, env):
        pass

    def act(self, obs, env):
        return self._rng.uniform(0, 512, 2)


TOY_POLICY = PolicySpec(ToyPolicy, "ToyPolicy", "1")


def collect_toy(root: Path, n: int, workers: int = 1, **kwargs) -> Path:
    return collect_demos(
        TOY_ID, n, seed=3, root=root, name="toy", workers=workers, policy=TOY_POLICY,
        progress=False, **kwargs,
    )  # fmt: skip


def rows_of(path: Path) -> dict[str, np.ndarray]:
    rows, _ = read_dataset(path)
    return {k: v.numpy().copy() for k, v in rows.flatten_keys(".").items()}


def assert_same_dataset(a: Path, b: Path) -> None:
    rows_a, rows_b = rows_of(a), rows_of(b)
    assert rows_a.keys() == rows_b.keys()
    for key in rows_a:
        np.testing.assert_array_equal(rows_a[key], rows_b[key], err_msg=key)
    meta_a = json.loads((a / "metadata.json").read_text())
    meta_b = json.loads((b / "metadata.json").read_text())
    assert meta_a == meta_b


def test_names_and_root(monkeypatch, tmp_path):
    assert dataset_name("KP/PushT-v0") == "pusht_expert"
    assert dataset_name("KP/PushTKeypoints-v0") == "pusht_keypoints_expert"
    assert parse_dataset_name("pusht_keypoints_human") == ("KP/PushTKeypoints-v0", "human")
    with pytest.raises(ValueError, match="env_id"):
        dataset_name("CartPole-v1")
    monkeypatch.setenv("KAN_POLICY_DATA_ROOT", str(tmp_path))
    assert default_dataset_root() == tmp_path
    monkeypatch.delenv("KAN_POLICY_DATA_ROOT")
    assert default_dataset_root() == Path.home() / ".cache/kan_policy/datasets"


def test_registration_hook_waits_for_torchrl():
    code = (
        "import sys\n"
        "from kan_policy.envs.dataset_catalog import register_kp_datasets\n"
        "register_kp_datasets()\n"
        "assert 'torchrl' not in sys.modules\n"
        "from torchrl.data.datasets.utils import _get_dataset_factory\n"
        "print(_get_dataset_factory('kp').__name__)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "KPDemoExperienceReplay"


def test_toy_collection_indices_and_seeds(tmp_path):
    path = collect_toy(tmp_path, 4)
    meta = json.loads((path / "metadata.json").read_text())
    rows = rows_of(path)
    # Attempt k uses seed 3*1e6+k; seeds divisible by 3 fail, so the first 4 successes are
    # attempts 1, 2, 4, 5 (3_000_000 is divisible by 3).
    expected_used = [attempt_seed(3, k) for k in (1, 2, 4, 5)]
    assert meta["episode_seeds"] == expected_used
    assert meta["seeds_attempted"] == [attempt_seed(3, k) for k in range(6)]
    assert (meta["episodes_attempted"], meta["episodes_succeeded"]) == (6, 4)
    lengths = [3 + s % 4 for s in expected_used]
    assert meta["episode_lengths"] == lengths
    np.testing.assert_array_equal(rows["episode"], np.repeat(np.arange(4), lengths))
    np.testing.assert_array_equal(rows["step"], np.concatenate([np.arange(n) for n in lengths]))
    ends = np.cumsum(lengths) - 1
    assert rows["next.done"][:, 0].nonzero()[0].tolist() == ends.tolist()
    assert rows["next.terminated"][:, 0].nonzero()[0].tolist() == ends.tolist()
    # next.observation of a step is the observation of the following step within an episode.
    inner = np.setdiff1d(np.arange(len(rows["step"])), ends)
    np.testing.assert_array_equal(rows["next.observation"][inner], rows["observation"][inner + 1])
    assert not (tmp_path / "toy.staging").exists()


def test_resume_after_completed_and_interrupted_runs(tmp_path, monkeypatch):
    reference = collect_toy(tmp_path / "ref", 4)

    collect_toy(tmp_path / "grown", 2)
    assert_same_dataset(collect_toy(tmp_path / "grown", 4), reference)

    real_run = demo_collection._run_attempt
    calls = []

    def interrupted(config, index, staging):
        calls.append(index)
        if index == 4 and len(calls) == 5:  # Ctrl-C during the first run's 5th attempt only
            raise KeyboardInterrupt
        return real_run(config, index, staging)

    monkeypatch.setattr(demo_collection, "_run_attempt", interrupted)
    with pytest.raises(KeyboardInterrupt):
        collect_toy(tmp_path / "cut", 4)
    staging = tmp_path / "cut" / "toy.staging"
    assert sorted(p.name for p in staging.glob("attempt_*")) == [
        f"attempt_{k:07d}.npz" for k in range(4)
    ]
    assert not list(staging.glob("*.tmp-*"))
    assert not (tmp_path / "cut" / "toy").exists()

    calls.clear()
    resumed = collect_toy(tmp_path / "cut", 4)
    assert calls == [4, 5]  # finished attempts are not run again
    assert_same_dataset(resumed, reference)
    assert not staging.exists()


def test_same_dataset_for_any_worker_count(tmp_path):
    one = collect_toy(tmp_path / "one", 5, workers=1)
    two = collect_toy(tmp_path / "two", 5, workers=2)
    assert_same_dataset(one, two)


def test_existing_dataset_with_other_settings_is_refused(tmp_path):
    collect_toy(tmp_path, 2)
    with pytest.raises(ValueError, match="overwrite"):
        collect_demos(
            TOY_ID, 2, seed=4, root=tmp_path, name="toy", workers=1, policy=TOY_POLICY,
            progress=False,
        )  # fmt: skip


def test_bad_collection_arguments(tmp_path):
    with pytest.raises(ValueError, match="n_episodes"):
        collect_toy(tmp_path, 0)
    with pytest.raises(ValueError, match="workers"):
        collect_toy(tmp_path, 1, workers=0)
    with pytest.raises(RuntimeError, match="attempts"):
        collect_toy(tmp_path, 3, max_attempts=3)


def test_load_dataset_replay_buffer(tmp_path):
    collect_toy(tmp_path, 3)
    rb = load_dataset("kp:toy", root=tmp_path, batch_size=5)
    assert len(rb) == rb.metadata["n_steps"]
    sample = rb.sample()
    assert sample.batch_size == torch.Size([5])
    assert sample["observation"].shape == (5, 5) and sample["action"].dtype == torch.float32
    with pytest.raises(RuntimeError):
        rb.extend(sample)


def test_missing_dataset_says_how_to_generate(tmp_path):
    with pytest.raises(FileNotFoundError) as err:
        load_dataset("kp:pusht_expert", root=tmp_path)
    command = "kan-policy collect --env KP/PushT-v0 --episodes 200 --seed 0"
    command += f" --out {tmp_path}"
    assert command in str(err.value)


@pytest.mark.parametrize(
    ("damage", "error", "needle"),
    [
        ("missing_metadata", FileNotFoundError, "metadata.json"),
        ("missing_memmap", FileNotFoundError, "coverage.memmap"),
        ("truncated_memmap", CorruptDatasetError, "action.memmap"),
        ("bad_json", CorruptDatasetError, "metadata.json"),
        ("wrong_length", CorruptDatasetError, "n_steps"),
        ("wrong_episode_lengths", CorruptDatasetError, "'episode'"),
    ],
)
def test_corrupt_dataset_errors_name_the_problem(tmp_path, damage, error, needle):
    path = collect_toy(tmp_path, 3)
    meta_file = path / "metadata.json"
    meta = json.loads(meta_file.read_text())
    if damage == "missing_metadata":
        meta_file.unlink()
    elif damage == "missing_memmap":
        (path / "next" / "coverage.memmap").unlink()
    elif damage == "truncated_memmap":
        with open(path / "action.memmap", "r+b") as handle:
            handle.truncate(8)
    elif damage == "bad_json":
        meta_file.write_text("{not json")
    elif damage == "wrong_length":
        meta_file.write_text(json.dumps({**meta, "n_steps": meta["n_steps"] + 1}))
    elif damage == "wrong_episode_lengths":
        lengths = meta["episode_lengths"]
        lengths = [lengths[0] + 1, lengths[1] - 1, *lengths[2:]]
        meta_file.write_text(json.dumps({**meta, "episode_lengths": lengths}))
    with pytest.raises(error, match=needle):
        load_dataset("kp:toy", root=tmp_path)


def test_dataset_of_an_older_expert_version_warns(tmp_path):
    collect_demos("KP/PushT-v0", 1, seed=0, root=tmp_path, workers=1, progress=False)
    meta_file = tmp_path / "pusht_expert" / "metadata.json"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the current version loads silently
        load_dataset("kp:pusht_expert", root=tmp_path)
    meta = json.loads(meta_file.read_text())
    meta_file.write_text(json.dumps({**meta, "expert_version": "0"}))
    with pytest.warns(UserWarning, match=r"(?s)expert version '0'.*--overwrite"):
        load_dataset("kp:pusht_expert", root=tmp_path)


def test_pusht_expert_round_trip(tmp_path):
    """Three real expert episodes through collect_demos and load_dataset."""
    collect_demos("KP/PushT-v0", 3, seed=0, root=tmp_path, workers=1, progress=False)
    rb = load_dataset("kp:pusht_expert", root=tmp_path, batch_size=8)
    meta = rb.metadata
    assert (meta["env_id"], meta["expert"], meta["obs_dim"], meta["action_dim"]) == (
        "KP/PushT-v0",
        "PushTExpert",
        5,
        2,
    )
    assert meta["n_episodes"] == 3 and meta["episodes_succeeded"] == 3
    rows = rows_of(tmp_path / "pusht_expert")
    n = meta["n_steps"]
    assert rows["observation"].shape == (n, 5) and rows["next.observation"].shape == (n, 5)
    assert rows["action"].shape == (n, 2) and rows["state"].shape == (n, 5)
    assert rows["next.reward"].shape == (n, 1) and rows["next.coverage"].shape == (n,)
    ends = np.cumsum(meta["episode_lengths"]) - 1
    assert rows["next.done"][:, 0].nonzero()[0].tolist() == ends.tolist()
    assert rows["next.is_success"][ends].all() and rows["next.coverage"][ends].min() > 0.95
    np.testing.assert_allclose(
        rows["next.reward"][:, 0], np.clip(rows["next.coverage"] / 0.95, 0, 1), rtol=1e-6
    )
    # The state observation is the privileged state (angle taken modulo 2 pi).
    np.testing.assert_allclose(rows["observation"][:, :4], rows["state"][:, :4], atol=1e-3)
    np.testing.assert_allclose(
        rows["observation"][:, 4], rows["state"][:, 4] % (2 * np.pi), atol=1e-4
    )
    # Replaying the recorded actions from the recorded seeds, in the env they were collected
    # in, reproduces the episodes.
    env = gym.make("KP/PushT-v0", **meta["collection"]["env_kwargs"])
    first = slice(0, meta["episode_lengths"][0])
    obs, _ = env.reset(seed=meta["episode_seeds"][0])
    for action in rows["action"][first]:
        obs, *_ = env.step(action)
    np.testing.assert_allclose(obs, rows["next.observation"][first][-1], atol=1e-3)
