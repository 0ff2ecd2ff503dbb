"""Importer for Diffusion Policy's pusht_cchi_v7_replay.zarr (schema written by the test)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import zarr
from torchrl.data.datasets import load_dataset

from kan_policy.envs.dataset_catalog import register_kp_datasets
from kan_policy.envs.pusht.dp_zarr import import_pusht_zarr

register_kp_datasets()

GOAL_STATE = [100.0, 100.0, 256.0, 256.0, np.pi / 4]  # block exactly on the goal: coverage 1
FAR_STATE = [300.0, 300.0, 100.0, 420.0, 0.0]  # block far from the goal: coverage 0
EPISODE_ENDS = [4, 7]


def write_dp_zarr(path, drop: str | None = None):
    """A 2-episode buffer in DP's schema (zarr format 2, as DP's file)."""
    rng = np.random.default_rng(0)
    n = EPISODE_ENDS[-1]
    state = np.array([FAR_STATE] * n, dtype=np.float32)
    state[:, :2] += np.arange(n, dtype=np.float32)[:, None]  # distinct agent positions
    state[2] = GOAL_STATE  # the step after row 1 is on the goal
    arrays = {
        "data/state": state,
        "data/action": rng.uniform(0, 512, (n, 2)).astype(np.float32),
        "data/keypoint": rng.uniform(0, 512, (n, 9, 2)).astype(np.float32),
        "data/n_contacts": np.zeros((n, 1), dtype=np.float32),
        "meta/episode_ends": np.array(EPISODE_ENDS, dtype=np.int64),
    }
    root = zarr.open_group(str(path), mode="w", zarr_format=2)
    for key, value in arrays.items():
        if key != drop:
            root.create_array(key, data=value)
    return arrays


@pytest.mark.parametrize("env_id", ["KP/PushT-v0", "KP/PushTKeypoints-v0"])
def test_import_matches_dp_schema(tmp_path, env_id):
    source = write_dp_zarr(tmp_path / "pusht.zarr")
    path = import_pusht_zarr(tmp_path / "pusht.zarr", env_id=env_id, root=tmp_path / "data")
    name = "pusht_human" if env_id == "KP/PushT-v0" else "pusht_keypoints_human"
    assert path == tmp_path / "data" / name
    rb = load_dataset(f"kp:{name}", root=tmp_path / "data", batch_size=2)
    rows = rb.storage._storage
    state, action = source["data/state"], source["data/action"]
    if env_id == "KP/PushT-v0":
        expected_obs = state
    else:
        expected_obs = np.concatenate([source["data/keypoint"].reshape(-1, 18), state[:, :2]], 1)
    np.testing.assert_array_equal(rows["observation"].numpy(), expected_obs.astype(np.float32))
    np.testing.assert_array_equal(rows["action"].numpy(), action)
    np.testing.assert_array_equal(rows["state"].numpy(), state.astype(np.float64))
    np.testing.assert_array_equal(rows["episode"].numpy(), [0, 0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(rows["step"].numpy(), [0, 1, 2, 3, 0, 1, 2])
    done = rows["next", "done"].numpy()[:, 0]
    np.testing.assert_array_equal(done, [0, 0, 0, 1, 0, 0, 1])
    # next observation = next row within an episode; the last row repeats itself.
    next_index = [1, 2, 3, 3, 5, 6, 6]
    np.testing.assert_array_equal(
        rows["next", "observation"].numpy(), expected_obs[next_index].astype(np.float32)
    )
    np.testing.assert_array_equal(rows["next", "agent_pos"].numpy(), state[next_index, :2])
    # Only row 1 leads to the goal state (coverage 1); all others are far away (coverage 0).
    coverage = rows["next", "coverage"].numpy()
    np.testing.assert_allclose(coverage, [0, 1, 0, 0, 0, 0, 0], atol=1e-6)
    np.testing.assert_array_equal(rows["next", "is_success"].numpy(), coverage > 0.95)
    assert rows["next", "truncated"].numpy()[:, 0].tolist() == done.astype(bool).tolist()
    assert not rows["next", "terminated"].any()
    meta = json.loads((path / "metadata.json").read_text())
    assert (meta["env_id"], meta["source"], meta["n_episodes"], meta["n_steps"]) == (
        env_id,
        "human",
        2,
        7,
    )
    assert rb.sample()["observation"].dtype == torch.float32


@pytest.mark.parametrize("missing", ["data/state", "data/action", "meta/episode_ends"])
def test_missing_key_is_named(tmp_path, missing):
    write_dp_zarr(tmp_path / "pusht.zarr", drop=missing)
    with pytest.raises(ValueError, match=missing):
        import_pusht_zarr(tmp_path / "pusht.zarr", root=tmp_path / "data")
    assert not (tmp_path / "data" / "pusht_human").exists()


def test_missing_keypoints_only_matter_for_the_keypoint_env(tmp_path):
    write_dp_zarr(tmp_path / "pusht.zarr", drop="data/keypoint")
    import_pusht_zarr(tmp_path / "pusht.zarr", root=tmp_path / "data")
    with pytest.raises(ValueError, match="data/keypoint"):
        import_pusht_zarr(tmp_path / "pusht.zarr", env_id="KP/PushTKeypoints-v0", root=tmp_path)


def test_bad_episode_ends_and_paths(tmp_path):
    write_dp_zarr(tmp_path / "pusht.zarr")
    group = zarr.open_group(str(tmp_path / "pusht.zarr"), mode="r+")
    group["meta/episode_ends"][...] = np.array([4, 6])
    with pytest.raises(ValueError, match="episode_ends"):
        import_pusht_zarr(tmp_path / "pusht.zarr", root=tmp_path / "data")
    with pytest.raises(FileNotFoundError, match=r"nowhere\.zarr"):
        import_pusht_zarr(tmp_path / "nowhere.zarr", root=tmp_path / "data")
    with pytest.raises(ValueError, match="env_id"):
        import_pusht_zarr(tmp_path / "pusht.zarr", env_id="CartPole-v1")
