"""robomimic HDF5: import of schema-exact files (v0.1 and robosuite-1.5 era), export, replay."""

from __future__ import annotations

import json

import gymnasium as gym
import h5py
import numpy as np
import pytest

from kan_policy.agents import cli
from kan_policy.envs import get_task
from kan_policy.envs.dataset_catalog import dataset_name
from kan_policy.envs.demo_dataset import read_dataset
from kan_policy.envs.robomimic.env import ROBOSUITE_OBJECT_KEY, make_robosuite_env, restore_state
from kan_policy.envs.robomimic.hdf5_io import (
    action_mode_of,
    export_robomimic_hdf5,
    import_robomimic_hdf5,
)
from kan_policy.envs.robomimic.operators import episode_operators

LIFT = get_task("KP/Lift-v0")
TRANSPORT = get_task("KP/Transport-v0")
# robomimic v0.1 (robosuite 1.2): one-part controller config, no env_version.
V01_ENV_ARGS = {
    "env_name": "Lift",
    "type": 1,
    "env_kwargs": {
        "has_renderer": False,
        "has_offscreen_renderer": True,
        "ignore_done": True,
        "use_object_obs": True,
        "use_camera_obs": True,
        "control_freq": 20,
        "controller_configs": {"type": "OSC_POSE", "input_max": 1, "control_delta": True},
        "robots": ["Panda"],
        "camera_names": ["agentview", "robot0_eye_in_hand"],
        "reward_shaping": False,
    },
}
# robosuite 1.5 era: the BASIC composite controller and env_version.
V15_ENV_ARGS = {
    "env_name": "Lift",
    "env_version": "1.5.1",
    "type": 1,
    "env_kwargs": {
        "robots": ["Panda"],
        "controller_configs": {"type": "BASIC", "body_parts": {"right": {"type": "OSC_POSE"}}},
        "control_freq": 20,
        "use_object_obs": True,
        "use_camera_obs": False,
        "ignore_done": True,
    },
}


# robomimic's Transport files (robosuite 1.5 era): two Pandas, the older configuration name.
TRANSPORT_ENV_ARGS = {
    "env_name": "TwoArmTransport",
    "env_version": "1.5.1",
    "type": 1,
    "env_kwargs": {
        "robots": ["Panda", "Panda"],
        "env_configuration": "single-arm-opposed",
        "controller_configs": {"type": "BASIC", "body_parts": {"right": {"type": "OSC_POSE"}}},
        "control_freq": 20,
    },
}


# robomimic's split of _write_file's two demos
SPLIT = {"train": ["demo_0"], "valid": ["demo_1"]}
# The MH files' operator keys (robomimic v0.1 lift_mh): per operator and per proficiency level.
OPERATOR_KEYS = {
    f"{level}{operator}"
    for level in ("better", "okay", "worse")
    for operator in ("", "_operator_1", "_operator_2")
}


def _write_masks(file, masks):
    """``mask/<key>`` as robomimic writes them: fixed-length bytes demo names."""
    for key, demos in masks.items():
        file.create_dataset(f"mask/{key}", data=np.array(demos, dtype="S"))


def _masks(file):
    return {key: [m.decode() for m in file["mask"][key][()]] for key in file["mask"]}


def _write_file(path, env_args, lengths=(4, 3), obs_keys=None, drop=(), task=LIFT, masks=SPLIT):
    rng = np.random.default_rng(0)
    dims = {f.name: f.dim for f in task.observation}
    obs_keys = list(dims) if obs_keys is None else obs_keys
    with h5py.File(path, "w") as file:
        data = file.create_group("data")
        data.attrs["total"] = sum(lengths)
        data.attrs["env_args"] = json.dumps(env_args)
        for i, n in enumerate(lengths):
            demo = data.create_group(f"demo_{i}")
            demo.attrs["num_samples"] = n
            demo.attrs["model_file"] = "<mujoco/>"
            arrays = {
                "actions": rng.uniform(-1, 1, (n, task.action_dim)),
                "states": rng.normal(size=(n, task.state_dim)),
                "rewards": np.eye(n)[-1],
                "dones": np.eye(n)[-1].astype(np.int64),
            }
            for key in obs_keys:
                shape = (n, 84, 84, 3) if key.endswith("image") else (n, dims[key])
                arrays[f"obs/{key}"] = rng.normal(size=shape)
                arrays[f"next_obs/{key}"] = rng.normal(size=shape)
            for key, value in arrays.items():
                if key not in drop:
                    demo.create_dataset(key, data=value)
        _write_masks(file, masks)
    return path


@pytest.mark.parametrize("env_args", [V01_ENV_ARGS, V15_ENV_ARGS], ids=["v0.1", "robosuite-1.5"])
def test_schema_exact_files_import(tmp_path, env_args):
    keys = [f.name for f in LIFT.observation] + ["agentview_image"]  # images are ignored
    path = _write_file(tmp_path / "lift.hdf5", env_args, obs_keys=keys)
    dest = import_robomimic_hdf5(path, root=tmp_path / "data")
    assert dest.name == dataset_name("KP/Lift-v0", "robomimic")
    rows, metadata = read_dataset(dest)
    assert metadata["episode_lengths"] == [4, 3] and metadata["masks"]["valid"] == ["demo_1"]
    assert episode_operators(metadata) is None  # a ph-like file: no operator keys
    with h5py.File(path) as file:
        demo = file["data/demo_1"]
        expected = np.concatenate([demo[f"obs/{f.name}"][()] for f in LIFT.observation], 1)
        np.testing.assert_allclose(rows["observation"][4:].numpy(), expected, rtol=1e-6)
        np.testing.assert_array_equal(rows["state"][4:].numpy(), demo["states"][()])
        eef = demo["next_obs/robot0_eef_pos"][()]
        np.testing.assert_allclose(rows["next", "eef_pos"][4:].numpy(), eef)
    assert rows["next", "is_success"].numpy().tolist() == [0, 0, 0, 1, 0, 0, 1]
    assert rows["next", "terminated"][:, 0].numpy().tolist() == [0, 0, 0, 1, 0, 0, 1]


def test_the_operator_masks_of_an_mh_file_import_as_the_episodes_operators(tmp_path):
    masks = {
        **SPLIT,
        "20_percent": ["demo_1"],  # other filter keys are kept, not read as operators
        "better": ["demo_1"],
        "better_operator_2": ["demo_1"],
        "worse": ["demo_0"],
        "worse_operator_1": ["demo_0"],
        "okay_operator_1": [],
    }
    path = _write_file(tmp_path / "lift_mh.hdf5", V01_ENV_ARGS, lengths=(4, 3, 2), masks=masks)
    _, metadata = read_dataset(import_robomimic_hdf5(path, root=tmp_path / "data"))
    assert metadata["masks"] == masks
    # demo_2 is in no operator's mask
    assert episode_operators(metadata) == ["worse_operator_1", "better_operator_2", None]


def test_an_mh_file_without_operator_masks_imports_without_operators(tmp_path):
    masks = {**SPLIT, "20_percent": ["demo_0"], "better": ["demo_0"], "worse": ["demo_1"]}
    path = _write_file(tmp_path / "lift_mh.hdf5", V15_ENV_ARGS, masks=masks)
    _, metadata = read_dataset(import_robomimic_hdf5(path, root=tmp_path / "data"))
    assert metadata["masks"] == masks and metadata["episode_lengths"] == [4, 3]
    assert episode_operators(metadata) is None


def test_a_demo_in_two_operators_masks_is_refused(tmp_path):
    masks = {**SPLIT, "okay_operator_1": ["demo_1"], "okay_operator_2": ["demo_0", "demo_1"]}
    path = _write_file(tmp_path / "lift_mh.hdf5", V15_ENV_ARGS, masks=masks)
    with pytest.raises(ValueError, match="demo_1 is in two operators' masks: okay_operator_1"):
        import_robomimic_hdf5(path, root=tmp_path / "data")
    assert not (tmp_path / "data").exists()


def test_a_schema_exact_transport_file_imports_both_arms(tmp_path):
    path = _write_file(tmp_path / "transport.hdf5", TRANSPORT_ENV_ARGS, task=TRANSPORT)
    rows, metadata = read_dataset(import_robomimic_hdf5(path, root=tmp_path / "data"))
    assert metadata["env_id"] == "KP/Transport-v0" and metadata["episode_lengths"] == [4, 3]
    assert rows["observation"].shape == (7, 59) and rows["action"].shape == (7, 14)
    with h5py.File(path) as file:
        demo = file["data/demo_0"]
        expected = np.concatenate([demo[f"obs/{f.name}"][()] for f in TRANSPORT.observation], 1)
        np.testing.assert_allclose(rows["observation"][:4].numpy(), expected, rtol=1e-6)
        eef = [demo[f"next_obs/robot{i}_eef_pos"][()] for i in (0, 1)]
        np.testing.assert_allclose(rows["next", "eef_pos"][:4].numpy(), np.stack(eef, 1))


def test_a_transport_file_without_robot1_keys_is_refused(tmp_path):
    keys = [f.name for f in TRANSPORT.observation if f.name != "robot1_eef_quat"]
    path = _write_file(tmp_path / "t.hdf5", TRANSPORT_ENV_ARGS, obs_keys=keys, task=TRANSPORT)
    with pytest.raises(ValueError, match="lacks 'robot1_eef_quat'"):
        import_robomimic_hdf5(path, root=tmp_path / "data")


@pytest.fixture(scope="module")
def recorded_transport(tmp_path_factory):
    """Five random-action Transport steps written as robomimic writes them (real states), by
    a worse operator, imported: ``(dataset directory, the recorded steps)``."""
    tmp_path = tmp_path_factory.mktemp("transport")
    env = gym.make("KP/Transport-v0")
    obs, info = env.reset(seed=0)
    steps = {"obs": [], "next_obs": [], "states": [], "actions": []}
    for action in np.random.default_rng(0).uniform(-1, 1, (5, 14)):
        steps["obs"].append(obs)
        steps["states"].append(info["sim_state"])
        steps["actions"].append(action)
        obs, _, _, _, info = env.step(action)
        steps["next_obs"].append(obs)
    model_file = env.unwrapped.robosuite_env.sim.model.get_xml()
    env.close()
    path = tmp_path / "recorded.hdf5"
    with h5py.File(path, "w") as file:
        data = file.create_group("data")
        data.attrs["total"] = 5
        data.attrs["env_args"] = json.dumps(TRANSPORT_ENV_ARGS)
        demo = data.create_group("demo_0")
        demo.attrs["num_samples"] = 5
        demo.attrs["model_file"] = model_file
        demo.create_dataset("actions", data=np.stack(steps["actions"]))
        demo.create_dataset("states", data=np.stack(steps["states"]))
        demo.create_dataset("rewards", data=np.zeros(5))
        demo.create_dataset("dones", data=np.eye(5, dtype=np.int64)[-1])
        for prefix in ("obs", "next_obs"):
            for key in steps[prefix][0]:
                demo.create_dataset(
                    f"{prefix}/{key}", data=np.stack([o[key] for o in steps[prefix]])
                )
        masks = {"train": ["demo_0"], "valid": [], "worse": ["demo_0"]}
        _write_masks(file, {**masks, "worse_operator_2": ["demo_0"]})
    return import_robomimic_hdf5(path, root=tmp_path / "a"), steps


def test_a_recorded_transport_episode_exports_and_imports_back(recorded_transport, tmp_path):
    # The recorded episode exported and imported again: every column, robot1's keys
    # included, and its operator survive.
    imported, steps = recorded_transport
    out = export_robomimic_hdf5(imported, tmp_path / "transport.hdf5")
    with h5py.File(out) as file:
        kwargs = json.loads(file["data"].attrs["env_args"])["env_kwargs"]
        assert kwargs["robots"] == ["Panda", "Panda"] and kwargs["env_configuration"] == "opposed"
        demo = file["data/demo_0"]
        assert demo["actions"].shape == (5, 14) and demo["states"].shape == (5, 115)
        assert demo["obs/object"].shape == (5, 41)
        recorded = np.stack([o["robot1_eef_pos"] for o in steps["next_obs"]])
        # (the dataset stores float32 observations)
        np.testing.assert_allclose(demo["next_obs/robot1_eef_pos"][()], recorded, rtol=1e-6)
        masks = _masks(file)
    assert set(masks) == {"train", "valid", *OPERATOR_KEYS}
    assert {k for k, demos in masks.items() if demos} == {"train", "worse", "worse_operator_2"}
    first, first_metadata = read_dataset(imported)
    back, metadata = read_dataset(import_robomimic_hdf5(out, root=tmp_path / "b"))
    assert episode_operators(metadata) == episode_operators(first_metadata) == ["worse_operator_2"]
    # next.eef_pos (float64) is read from next_obs: the export's float32-rounded observation.
    assert back["next", "eef_pos"].shape == (5, 2, 3)
    np.testing.assert_allclose(
        back["next", "eef_pos"].numpy(), first["next", "eef_pos"].numpy(), rtol=1e-6
    )
    for key in ("observation", "action", "state", "next.observation", "next.is_success"):
        original, again = first.flatten_keys(".")[key], back.flatten_keys(".")[key]
        np.testing.assert_array_equal(original.numpy(), again.numpy(), err_msg=key)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"obs_keys": ["agentview_image", "robot0_eye_in_hand_image"]}, "lacks 'object'"),
        ({"drop": ("rewards",)}, "lacks 'rewards'"),
        ({"env_args": {**V15_ENV_ARGS, "env_name": "Stack"}}, "'Stack' is not one of"),
        ({"env_args": {**V15_ENV_ARGS, "type": 2}}, "not robosuite"),
        ({"env_id": "KP/Can-v0"}, r"not KP/Can-v0"),
    ],
)
def test_bad_files_are_refused_naming_the_key(tmp_path, change, message):
    env_id = change.pop("env_id", None)
    path = _write_file(tmp_path / "bad.hdf5", change.pop("env_args", V15_ENV_ARGS), **change)
    with pytest.raises(ValueError, match=message):
        import_robomimic_hdf5(path, env_id=env_id, root=tmp_path / "data")
    assert not (tmp_path / "data").exists()


@pytest.fixture(scope="module")
def lift_demos(tmp_path_factory):
    """One Lift expert episode collected with ``kan-policy collect`` (the CLI path)."""
    root = tmp_path_factory.mktemp("data")
    argv = ["collect", "--env", "KP/Lift-v0", "--episodes", "1", "--workers", "1"]
    assert cli.main([*argv, "--out", str(root)]) == 0
    return root / dataset_name("KP/Lift-v0")


def test_collected_demos_have_the_flat_layout(lift_demos):
    rows, metadata = read_dataset(lift_demos)
    assert rows["observation"].shape[-1] == 19 and rows["state"].shape[-1] == 32
    assert metadata["expert"] == "LiftExpert" and metadata["episodes_succeeded"] == 1
    assert bool(rows["next", "is_success"][-1]) and bool(rows["next", "terminated"][-1])


def test_export_writes_the_schema_and_imports_back(lift_demos, tmp_path):
    out = export_robomimic_hdf5(lift_demos, tmp_path / "lift.hdf5")
    rows, metadata = read_dataset(lift_demos)
    n = metadata["n_steps"]
    with h5py.File(out) as file:
        data = file["data"]
        assert data.attrs["total"] == n and json.loads(data.attrs["env_args"])["type"] == 1
        demo = data["demo_0"]
        assert demo.attrs["num_samples"] == n and "<mujoco" in demo.attrs["model_file"]
        assert demo["actions"].shape == (n, 7) and demo["states"].shape == (n, 32)
        assert demo["obs/object"].shape == (n, 10)
        assert demo["next_obs/robot0_eef_quat"].shape == (n, 4)
        assert demo["dones"][-1] == 1 and demo["rewards"][-1] == 1.0
        # a ph (expert) dataset: robomimic's split, no operator keys
        assert _masks(file) == {"train": ["demo_0"], "valid": []}
        assert file["mask/valid"].dtype.kind == "S"
    back, back_metadata = read_dataset(import_robomimic_hdf5(out, root=tmp_path / "data"))
    assert episode_operators(metadata) is None and episode_operators(back_metadata) is None
    for key in ("observation", "action", "state", "next.observation", "next.is_success"):
        original, imported = rows.flatten_keys(".")[key], back.flatten_keys(".")[key]
        np.testing.assert_array_equal(original.numpy(), imported.numpy(), err_msg=key)
    with pytest.raises(ValueError, match="exists"):
        export_robomimic_hdf5(lift_demos, out)


def test_export_command_writes_the_file_and_refuses_bad_requests(lift_demos, tmp_path, capsys):
    out = tmp_path / "lift.hdf5"
    argv = ["export", "--env", "KP/Lift-v0", "--out", str(out), "--root", str(lift_demos.parent)]
    assert cli.main(argv) == 0
    with h5py.File(out) as file:
        assert file["data/demo_0/actions"].shape[-1] == 7
    written = out.stat().st_mtime_ns
    bad = {
        "exists": argv,  # no --overwrite
        "has no exporters": ["export", "--env", "KP/PushT-v0", "--out", str(tmp_path / "x")],
        "collect it first": [*argv[:4], str(tmp_path / "y.hdf5"), "--root", str(tmp_path)],
        "not 'zarr'": [*argv, "--format", "zarr", "--overwrite"],
    }
    for message, bad_argv in bad.items():
        with pytest.raises(SystemExit):
            cli.main(bad_argv)
        assert message in capsys.readouterr().err
    assert out.stat().st_mtime_ns == written and not (tmp_path / "y.hdf5").exists()
    assert cli.main([*argv, "--overwrite"]) == 0


@pytest.mark.slow  # the Push-T expert: ~10 s
def test_exporting_another_tasks_dataset_is_refused(tmp_path):
    cli.main(["collect", "--env", "KP/PushT-v0", "--episodes", "1", "--workers", "1",
              "--out", str(tmp_path)])  # fmt: skip
    with pytest.raises(ValueError, match="not a robomimic task"):
        export_robomimic_hdf5(tmp_path / dataset_name("KP/PushT-v0"), tmp_path / "x.hdf5")


#: The replayed observations' largest deviation from the file's: a ``kp:`` dataset stores
#: actions as float32, so the replay runs rounded actions (~2e-6 over a Transport episode).
REPLAY_ATOL = 1e-5


def replay_in_raw_robosuite(path) -> list[tuple[bool, float]]:
    """Robomimic's playback: a raw env from ``env_args``, ``model_file``, ``states[0]``, actions.

    Per demo: success, and the largest deviation of the replayed observations (restored, then
    after each action) from the file's ``obs`` and ``next_obs``.
    """
    with h5py.File(path) as file:
        args = json.loads(file["data"].attrs["env_args"])
        env = make_robosuite_env(env_name=args["env_name"], **args["env_kwargs"])
        replays = []
        for name in sorted(file["data"]):
            demo = file["data"][name]
            env.reset()
            env.reset_from_xml_string(demo.attrs["model_file"])
            env.sim.reset()
            raw = restore_state(env, demo["states"][0])
            keys = {k: ROBOSUITE_OBJECT_KEY if k == "object" else k for k in demo["obs"]}
            deviation = max(np.abs(raw[r] - demo["obs"][k][0]).max() for k, r in keys.items())
            success = False
            for step, action in enumerate(demo["actions"][()]):
                raw, _, _, _ = env.step(action)
                success = success or bool(env._check_success())
                for key, raw_key in keys.items():
                    error = np.abs(raw[raw_key] - demo["next_obs"][key][step]).max()
                    deviation = max(deviation, float(error))
            replays.append((success, deviation))
        env.close()
    return replays


def test_an_exported_demo_replays_to_success_in_raw_robosuite(lift_demos, tmp_path):
    out = export_robomimic_hdf5(lift_demos, tmp_path / "lift.hdf5")
    [(success, deviation)] = replay_in_raw_robosuite(out)
    assert success and deviation < REPLAY_ATOL


def test_an_exported_transport_episode_replays_to_its_observations(recorded_transport, tmp_path):
    # Both arms' 14-D actions from the stored states[0], in a raw two-arm env of env_args.
    out = export_robomimic_hdf5(recorded_transport[0], tmp_path / "transport.hdf5")
    [(_, deviation)] = replay_in_raw_robosuite(out)
    assert deviation < REPLAY_ATOL


#: Measured drift of a replayed expert demo's observations (seed 0): the flattened state omits
#: MuJoCo's solver warm start, so contacts (grasps, the can in the bin) amplify tiny differences:
#: Can 2.9e-4, Square 1.2e-5. Tool Hang's tight frame insertion amplifies them to centimetres
#: (and its relative-quaternion observables differ from the start), yet the replay succeeds:
#: only success is required there.
PH_REPLAY_ATOL = {"KP/Can-v0": 1e-3, "KP/Square-v0": 1e-4, "KP/ToolHang-v0": np.inf}


@pytest.mark.slow  # one expert episode and its replay: Can ~10 s, Square ~10 s, Tool Hang ~20 s
@pytest.mark.parametrize("env_id", sorted(PH_REPLAY_ATOL))
def test_an_exported_ph_demo_replays_to_success_and_imports_back(tmp_path, env_id):
    # Lift is the default suite's case, Transport the next test's.
    argv = ["collect", "--env", env_id, "--episodes", "1", "--workers", "1"]
    assert cli.main([*argv, "--out", str(tmp_path / "data")]) == 0
    demos = tmp_path / "data" / dataset_name(env_id)
    out = export_robomimic_hdf5(demos, tmp_path / "demo.hdf5")
    [(success, deviation)] = replay_in_raw_robosuite(out)
    assert success and deviation < PH_REPLAY_ATOL[env_id]
    rows, metadata = read_dataset(import_robomimic_hdf5(out, root=tmp_path / "back"))
    original, _ = read_dataset(demos)
    assert metadata["env_id"] == env_id
    np.testing.assert_array_equal(rows["action"].numpy(), original["action"].numpy())
    np.testing.assert_array_equal(rows["observation"].numpy(), original["observation"].numpy())


@pytest.mark.slow  # a Transport episode (~370-380 steps), then its replay: 25-40 s each
@pytest.mark.parametrize("source", ["expert", "mh"])
def test_an_exported_transport_expert_demo_replays_to_success(tmp_path, source):
    argv = ["collect", "--env", "KP/Transport-v0", "--episodes", "1", "--workers", "1"]
    assert cli.main([*argv, "--source", source, "--out", str(tmp_path)]) == 0
    demos = tmp_path / dataset_name("KP/Transport-v0", source)
    out = export_robomimic_hdf5(demos, tmp_path / "transport.hdf5")
    with h5py.File(out) as file:
        assert file["data/demo_0/actions"].shape[-1] == 14
        masks = _masks(file)
    if source == "mh":  # robomimic MH's keys; attempt 0 of seed 0: the first better operator
        assert set(masks) == {"train", "valid", *OPERATOR_KEYS}
        assert {key for key, demos in masks.items() if demos} == {
            "train",
            "better",
            "better_operator_1",
        }
    else:  # the ph expert's: no operator keys
        assert set(masks) == {"train", "valid"}
    [(success, deviation)] = replay_in_raw_robosuite(out)
    assert success and deviation < REPLAY_ATOL


# --- absolute actions -----------------------------------------------------------------------------
def _absolute(env_args):
    """``env_args`` with robosuite 1.5's absolute-input arm config."""
    kwargs = env_args["env_kwargs"]
    right = {"type": "OSC_POSE", "input_type": "absolute", "input_ref_frame": "world"}
    config = {**kwargs["controller_configs"], "body_parts": {"right": right}}
    return {**env_args, "env_kwargs": {**kwargs, "controller_configs": config}}


# Diffusion Policy's low_dim_abs.hdf5 (robosuite 1.4 era): control_delta false.
DP_ABS_ENV_ARGS = {
    **V01_ENV_ARGS,
    "env_kwargs": {
        **V01_ENV_ARGS["env_kwargs"],
        "controller_configs": {"type": "OSC_POSE", "input_max": 1, "control_delta": False},
    },
}


@pytest.mark.parametrize(
    "env_args",
    [DP_ABS_ENV_ARGS, _absolute(V15_ENV_ARGS)],
    ids=["dp-robosuite-1.4", "robosuite-1.5"],
)
def test_absolute_files_import_as_the_absolute_task(tmp_path, env_args):
    assert action_mode_of(env_args["env_kwargs"]) == "absolute"
    path = _write_file(tmp_path / "lift_abs.hdf5", env_args)
    dest = import_robomimic_hdf5(path, root=tmp_path / "data")
    assert dest.name == dataset_name("KP/LiftAbs-v0", "robomimic") == "lift_abs_robomimic"
    _, metadata = read_dataset(dest)
    assert metadata["env_id"] == "KP/LiftAbs-v0"
    with pytest.raises(ValueError, match="not KP/Lift-v0"):
        import_robomimic_hdf5(path, env_id="KP/Lift-v0", root=tmp_path / "other")


def test_absolute_files_of_a_task_without_an_absolute_variant_are_refused(tmp_path):
    path = _write_file(tmp_path / "t.hdf5", _absolute(TRANSPORT_ENV_ARGS), task=TRANSPORT)
    with pytest.raises(ValueError, match="absolute actions of 'TwoArmTransport': no such task"):
        import_robomimic_hdf5(path, root=tmp_path / "data")
    assert action_mode_of(V15_ENV_ARGS["env_kwargs"]) == "delta"
    assert action_mode_of(V01_ENV_ARGS["env_kwargs"]) == "delta"


def test_an_exported_absolute_demo_rebuilds_an_absolute_env_and_replays_to_success(tmp_path):
    root = tmp_path / "data"
    argv = ["collect", "--env", "KP/LiftAbs-v0", "--episodes", "1", "--workers", "1"]
    assert cli.main([*argv, "--out", str(root)]) == 0
    demos = root / dataset_name("KP/LiftAbs-v0")
    assert demos.name == "lift_abs_expert"
    out = export_robomimic_hdf5(demos, tmp_path / "lift_abs.hdf5")
    with h5py.File(out) as file:
        kwargs = json.loads(file["data"].attrs["env_args"])["env_kwargs"]
        arm = kwargs["controller_configs"]["body_parts"]["right"]
        assert (arm["type"], arm["input_type"], arm["input_ref_frame"]) == (
            "OSC_POSE",
            "absolute",
            "world",
        )
        actions = file["data/demo_0/actions"][()]
        # target positions (m), not normalised deltas: at the table, ~1 m up
        assert actions.shape[-1] == 7 and actions[:, 2].min() > 0.8
    assert action_mode_of(kwargs) == "absolute"
    rows, metadata = read_dataset(import_robomimic_hdf5(out, root=tmp_path / "back"))
    assert metadata["env_id"] == "KP/LiftAbs-v0"
    original, _ = read_dataset(demos)
    np.testing.assert_array_equal(rows["action"].numpy(), original["action"].numpy())
    [(success, deviation)] = replay_in_raw_robosuite(out)
    assert success and deviation < REPLAY_ATOL
