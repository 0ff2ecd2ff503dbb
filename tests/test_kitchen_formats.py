"""Kitchen data formats: DP arrays and D4RL HDF5; completions re-derived from observations."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from kan_policy.envs.demo_collection import collect_demos
from kan_policy.envs.demo_dataset import read_dataset
from kan_policy.envs.kitchen.env import KitchenEnv, completions
from kan_policy.envs.kitchen.formats import import_d4rl_hdf5, import_dp_kitchen
from kan_policy.envs.kitchen.task import ENV_ID, SUBTASKS

SLIDE = SUBTASKS.index("slide cabinet")
LENGTHS = (6, 4)


@pytest.fixture(scope="module")
def episodes():
    """Two short episodes of real 60-D observations; the slide cabinet opens at row 3 of one."""
    env = KitchenEnv()
    rng = np.random.default_rng(0)
    out = []
    for seed, n in enumerate(LENGTHS):
        obs = [env.reset(seed=seed)[0]]
        actions = rng.uniform(-0.2, 0.2, (n, 9)).astype(np.float32)
        for action in actions[:-1]:
            obs.append(env.step(action)[0])
        obs = np.array(obs)
        if seed == 0:
            obs[3:, 19] = 0.3  # slide cabinet qpos: within 0.3 of its goal 0.37
        out.append((obs, actions))
    env.close()
    return out


def _check_rows(path, episodes):
    rows, metadata = read_dataset(path)
    assert metadata["env_id"] == ENV_ID and metadata["episode_lengths"] == list(LENGTHS)
    np.testing.assert_allclose(
        rows["observation"].numpy(), np.concatenate([o for o, _ in episodes]), rtol=1e-6
    )
    first = slice(0, LENGTHS[0])
    completed = rows["next", "completed"][first].numpy()
    # Row t's next observation is row t + 1 (the last row repeats itself).
    assert completed[:, SLIDE].tolist() == [False, False, True, True, True, True]
    assert completed.sum() == 4 and not rows["next", "completed"][LENGTHS[0] :].numpy().any()
    assert rows["next", "reward"][first, 0].tolist() == [0, 0, 1, 0, 0, 0]
    assert rows["next", "completion_rank"][first].numpy()[:, SLIDE].tolist() == [0, 0, 1, 1, 1, 1]
    assert rows["next", "truncated"].numpy().sum() == 2  # 1 subtask is not a success (5)
    eef = rows["next", "eef_pos"].numpy()
    assert eef.shape == (sum(LENGTHS), 3) and 1.5 < eef[0, 2] < 2.5  # m, above the counter
    np.testing.assert_allclose(
        rows["state"][:, :30].numpy(), rows["observation"][:, :30].numpy(), atol=1e-6
    )


def test_dp_kitchen_arrays_import(tmp_path, episodes):
    t = max(LENGTHS)
    observations, actions = np.zeros((2, t, 60)), np.zeros((2, t, 9))
    mask = np.zeros((2, t))
    for i, (obs, act) in enumerate(episodes):
        observations[i, : len(obs)], actions[i, : len(act)], mask[i, : len(obs)] = obs, act, 1
    folder = tmp_path / "kitchen_demos_multitask"
    folder.mkdir()
    for file, array in zip(
        ("observations_seq.npy", "actions_seq.npy", "existence_mask.npy"),
        (observations, actions, mask),
    ):
        np.save(folder / file, array)
    _check_rows(import_dp_kitchen(folder, root=tmp_path), episodes)

    np.save(folder / "observations_seq.npy", observations[..., :59])
    with pytest.raises(ValueError, match="59 is gymnasium-robotics"):
        import_dp_kitchen(folder, root=tmp_path)
    np.save(folder / "observations_seq.npy", observations)
    mask[1, 0] = 0
    np.save(folder / "existence_mask.npy", mask)
    with pytest.raises(ValueError, match="prefix"):
        import_dp_kitchen(folder, root=tmp_path)


def test_d4rl_hdf5_import(tmp_path, episodes):
    file = tmp_path / "kitchen-mixed-v0.hdf5"
    observations = np.concatenate([o for o, _ in episodes])
    terminals = np.zeros(len(observations), dtype=bool)
    timeouts = np.zeros(len(observations), dtype=bool)
    timeouts[LENGTHS[0] - 1] = True  # the last episode ends at the end of the file
    with h5py.File(file, "w") as handle:
        handle["observations"] = observations
        handle["actions"] = np.concatenate([a for _, a in episodes])
        handle["terminals"], handle["timeouts"] = terminals, timeouts
    _check_rows(import_d4rl_hdf5(file, root=tmp_path), episodes)

    with h5py.File(file, "a") as handle:
        del handle["timeouts"]
    with pytest.raises(ValueError, match="timeouts"):
        import_d4rl_hdf5(file, root=tmp_path)
    with pytest.raises(FileNotFoundError):
        import_d4rl_hdf5(tmp_path / "nope.hdf5", root=tmp_path)


@pytest.fixture(scope="module")
def expert_demo(tmp_path_factory):
    """One expert episode that ends at its first subtask (the collection's env_kwargs override)."""
    root = tmp_path_factory.mktemp("kitchen")
    return collect_demos(
        ENV_ID, 1, root=root, workers=1, env_kwargs={"terminate_after": 1}, progress=False
    )


def test_a_demos_recorded_completions_are_rederived_from_its_observations(expert_demo):
    rows, metadata = read_dataset(expert_demo)
    assert metadata["collection"]["env_kwargs"] == {"terminate_after": 1}
    recorded = rows["next", "completed"].numpy()
    assert recorded[-1].sum() == 1 and not recorded[0].any()
    derived, rank = completions(rows["next", "observation"][:, :30].numpy().astype(np.float64))
    np.testing.assert_array_equal(derived, recorded)
    np.testing.assert_array_equal(rank, rows["next", "completion_rank"].numpy())
    # The exact simulator state agrees too (the state column is the qpos before each step).
    exact, _ = completions(rows["state"][1:, :30].numpy())
    np.testing.assert_array_equal(exact, recorded[:-1])


def test_minari_export_then_import_keeps_the_episode(tmp_path, expert_demo, monkeypatch):
    minari = pytest.importorskip("minari")
    from kan_policy.envs.kitchen.minari_format import export_minari, import_minari

    data_path = tmp_path / "minari"
    export_minari(expert_demo, "kp/kitchen/expert-v0", data_path=data_path)
    rows, _ = read_dataset(expert_demo)
    n = len(rows)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(data_path))
    episode = next(minari.load_dataset("kp/kitchen/expert-v0").iterate_episodes())
    # Minari's D4RL kitchen schema: a 59-D observation and per-subtask goals, T + 1 of them.
    assert episode.observations["observation"].shape == (n + 1, 59)
    assert set(episode.observations["desired_goal"]) == set(SUBTASKS)
    np.testing.assert_array_equal(episode.actions, rows["action"].numpy())

    monkeypatch.delenv("MINARI_DATASETS_PATH")
    back = import_minari("kp/kitchen/expert-v0", data_path=data_path, root=tmp_path)
    imported, metadata = read_dataset(back)
    assert metadata["origin"] == "Minari kp/kitchen/expert-v0" and len(imported) == n
    np.testing.assert_allclose(
        imported["observation"][:, :30].numpy(), rows["state"][:, :30].numpy(), atol=1e-6
    )
    np.testing.assert_array_equal(imported["observation"][:, 30:], rows["observation"][:, 30:])
    np.testing.assert_array_equal(imported["next", "completed"], rows["next", "completed"])
