"""robomimic's HDF5 demonstration files: export ``kp:`` datasets to them, import them.

The public schema (robomimic v0.1 and the robosuite-1.5 datasets alike)::

    data/                      attrs: total (samples), env_args (JSON: env_name, type=1
                                      (robosuite), env_kwargs for robosuite.make, env_version)
    data/demo_<i>/             attrs: num_samples, model_file (the MJCF XML)
        actions   (T, 7|14)    states (T, D): MuJoCo [time, qpos, qvel] before each action
        rewards   (T,)         dones  (T,)
        obs/<key> (T, d)       next_obs/<key> (T, d)
    mask/train, mask/valid     demo names (bytes)
    mask/better, ...           MH files: per proficiency level and operator (`operators`)

Export writes the low-dim keys of the task's observation layout (``object``,
``robot0_eef_pos``, ``robot0_eef_quat``, ``robot0_gripper_qpos``, and Transport's
``robot1_*`` keys), the env's robosuite kwargs
as ``env_kwargs`` and, per demo, the model XML of the episode's reset, so robomimic's playback
(``robosuite.make(env_name, **env_kwargs)``, reset to ``model_file`` and ``states[0]``, then
the recorded actions) repeats the demo. Import reads those keys (other keys, e.g. images, are
ignored; a missing one is an error naming it), ``actions``, ``states`` and ``rewards`` (success
= sparse reward 1), takes ``next_obs`` if present (else the next row; the last row repeats) and
writes a ``kp:`` dataset of the task named by ``env_name``; its ``next.eef_pos`` are the
``robot<i>_eef_pos`` of ``next_obs``, ``(T, 3)`` or Transport's ``(T, 2, 3)``.

Operators: export of a dataset whose episodes have operators
(:func:`~kan_policy.envs.robomimic.operators.episode_operators`: the ``mh`` source, or an
imported MH file) also writes the MH files' filter keys ``better``, ``okay``, ``worse`` and
``better_operator_1`` ... ``worse_operator_2`` (all nine, empty where no demo is theirs); import
keeps every mask (metadata ``masks``, with ``demo_names``), from which the same function reads
the episodes' operators back, so an export -> import round trip keeps them.

Absolute actions (``KP/<Task>Abs-v0``): export writes the absolute-input controller config
(robosuite 1.5's composite form: ``controller_configs["body_parts"]["right"]`` with
``input_type="absolute"`` and ``input_ref_frame="world"``), so the file's ``env_args`` rebuild
an env that the recorded target poses drive. Import reads a file as absolute (and of the
``Abs`` task) if an arm part of that form says ``input_type="absolute"``, or a robosuite-1.4
era config says ``control_delta: false`` (Diffusion Policy's ``low_dim_abs.hdf5`` files, whose
absolute poses are in the world frame too); else as delta.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from kan_policy.envs.dataset_catalog import dataset_name, default_dataset_root
from kan_policy.envs.robomimic.operators import demo_operators, episode_operators, operator_masks
from kan_policy.envs.robomimic.task import (
    ABSOLUTE,
    DELTA,
    TASKS,
    TASKS_BY_MODE,
    RobomimicTask,
    eef_shape,
)
from kan_policy.envs.task_registry import TaskSpec, get_task

SOURCE = "robomimic"  # the imported datasets' source name ("<task>_robomimic")
ROBOSUITE_ENV_TYPE = 1  # robomimic's EnvType.ROBOSUITE_TYPE
VALID_FRACTION = 0.1  # exported mask/valid share (robomimic's split_train_val default)
_DEMO = re.compile(r"demo_(\d+)")


def env_args(task: RobomimicTask) -> dict[str, Any]:
    """Robomimic's ``env_args`` of a task: what ``robosuite.make`` needs to rebuild the env."""
    from kan_policy.envs.robomimic.env import import_robosuite, robosuite_kwargs

    kwargs = robosuite_kwargs(task.env_name, action_mode=task.action_mode)
    env_name = kwargs.pop("env_name")
    return {
        "env_name": env_name,
        "env_version": import_robosuite().__version__,
        "type": ROBOSUITE_ENV_TYPE,
        "env_kwargs": kwargs,
    }


def export_robomimic_hdf5(
    dataset: str | os.PathLike, out: str | os.PathLike, *, overwrite: bool = False
) -> Path:
    """Write a ``kp:`` dataset of a robomimic task as a robomimic HDF5 file.

    Args:
        dataset: The dataset directory (e.g. ``ROOT/can_expert``).
        out: The ``.hdf5`` file to write.
        overwrite: Replace an existing ``out``.

    Returns:
        ``out``.

    Raises:
        ValueError: The dataset is not of a robomimic task (the message names its env and the
            robomimic ones), or ``out`` exists and ``overwrite`` is False.
    """
    import gymnasium as gym

    from kan_policy.envs.demo_dataset import read_dataset

    out = Path(out)
    if out.exists() and not overwrite:
        raise ValueError(f"{out} exists; pass overwrite=True (--overwrite) to replace it")
    rows, metadata = read_dataset(Path(dataset))
    task = _robomimic_task(metadata.get("env_id"), f"dataset {dataset}")
    spec = get_task(task.env_id)
    flat = rows.flatten_keys(".")
    columns = {k: flat[k].numpy() for k in flat.keys()}  # noqa: SIM118 (iterating a TensorDict yields rows)
    starts = np.cumsum([0, *metadata["episode_lengths"]])
    seeds = metadata.get("episode_seeds")
    operators = episode_operators(metadata)
    env = gym.make(task.env_id, disable_env_checker=True)
    tmp = out.with_name(f"{out.name}.tmp-{os.getpid()}")
    try:
        with h5py.File(tmp, "w") as file:
            data = file.create_group("data")
            names = []
            for episode in range(len(starts) - 1):
                seed = None if seeds is None else int(seeds[episode])
                env.reset(seed=seed, options={"state": columns["state"][starts[episode]]})
                model_file = env.unwrapped.robosuite_env.sim.model.get_xml()
                segment = slice(int(starts[episode]), int(starts[episode + 1]))
                names.append(f"demo_{episode}")
                _write_demo(data.create_group(names[-1]), spec, columns, segment, model_file)
            data.attrs["total"] = int(starts[-1])
            data.attrs["env_args"] = json.dumps(env_args(task), indent=4)
            valid = _valid_demos(len(names))
            masks = {
                split: [n for i, n in enumerate(names) if (i in valid) == keep]
                for split, keep in (("train", False), ("valid", True))
            }
            if operators is not None:
                masks.update(operator_masks(names, operators))
            for key, chosen in masks.items():
                # robomimic's own masks: fixed-length bytes (an empty one too)
                file.create_dataset(f"mask/{key}", data=np.array(chosen, dtype="S"))
        os.replace(tmp, out)
    finally:
        env.close()
        tmp.unlink(missing_ok=True)
    return out


def import_robomimic_hdf5(
    path: str | os.PathLike,
    *,
    env_id: str | None = None,
    root: str | os.PathLike | None = None,
    name: str | None = None,
) -> Path:
    """Convert a robomimic HDF5 file (low-dim observations) into a ``kp:`` dataset.

    Args:
        path: The ``.hdf5`` file.
        env_id: The task it must be of (e.g. ``"KP/Can-v0"``); default: the task of its
            ``env_args["env_name"]``.
        root: Dataset root; default :func:`~kan_policy.envs.dataset_catalog.default_dataset_root`.
        name: Dataset name; default ``dataset_name(env_id, "robomimic")``, e.g.
            ``"can_robomimic"``.

    Returns:
        The dataset directory; load it with ``load_dataset("kp:<name>", root=root)``.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: Not robomimic's schema, another env than ``env_id``, a non-robosuite env, or a
            required key missing or of the wrong shape (named in the message, e.g. a file with
            image observations only lacks ``obs/object``), or a demo in two operators' masks.
    """
    from kan_policy.envs.demo_dataset import concat_episodes, write_dataset

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"robomimic HDF5 file not found: {path}")
    with h5py.File(path, "r") as file:
        if "data" not in file:
            raise ValueError(f"{path}: no 'data' group; not a robomimic HDF5 file")
        data = file["data"]
        args = _read_env_args(data, path)
        task = _robomimic_task(_env_id_of(args, path), str(path))
        if env_id is not None and env_id != task.env_id:
            raise ValueError(f"{path} holds {args['env_name']!r} ({task.env_id}), not {env_id}")
        spec = get_task(task.env_id)
        demos = sorted((k for k in data if _DEMO.fullmatch(k)), key=lambda k: int(k[5:]))
        if not demos:
            raise ValueError(f"{path}: 'data' holds no demo_<i> groups")
        episodes = [_read_demo(data[k], spec, task, f"{path}:data/{k}") for k in demos]
        masks = {
            key: [m.decode() if isinstance(m, bytes) else str(m) for m in file["mask"][key][()]]
            for key in file.get("mask", {})
        }
    try:
        demo_operators(demos, masks)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None
    metadata = {
        "env_id": task.env_id,
        "source": SOURCE,
        "origin": "robomimic HDF5",
        "hdf5_path": str(path.resolve()),
        "env_args": args,
        "demo_names": demos,
        "masks": masks,
        "episodes_attempted": len(episodes),
        "episodes_succeeded": int(sum(bool(e["next.is_success"].any()) for e in episodes)),
    }
    root = Path(root) if root is not None else default_dataset_root()
    name = name if name is not None else dataset_name(task.env_id, SOURCE)
    return write_dataset(concat_episodes(episodes), metadata, root / name)


# --- helpers ----------------------------------------------------------------------------------
def _robomimic_task(env_id: object, where: str) -> RobomimicTask:
    tasks = [t for mode in TASKS_BY_MODE.values() for t in mode.values()]
    for task in tasks:
        if task.env_id == env_id:
            return task
    known = sorted(t.env_id for t in tasks)
    raise ValueError(f"{where} is of {env_id!r}, not a robomimic task ({known})")


def action_mode_of(env_kwargs: dict[str, Any]) -> str:
    """``"absolute"`` or ``"delta"``: the action mode of a file's ``env_kwargs`` (module doc)."""
    config = env_kwargs.get("controller_configs") or {}
    configs = config if isinstance(config, list) else [config]  # robosuite 1.4: one per robot
    for one in configs:
        if one.get("control_delta") is False:
            return ABSOLUTE
        parts = one.get("body_parts") or {}
        arms = parts.get("arms", parts)  # robosuite 1.5: body_parts[arm] or body_parts.arms[arm]
        if any(isinstance(p, dict) and p.get("input_type") == ABSOLUTE for p in arms.values()):
            return ABSOLUTE
    return DELTA


def _env_id_of(args: dict[str, Any], path: Path) -> str:
    env_name = args["env_name"]
    if env_name not in TASKS:
        raise ValueError(f"{path}: env_args env_name {env_name!r} is not one of {sorted(TASKS)}")
    mode = action_mode_of(args.get("env_kwargs") or {})
    tasks = TASKS_BY_MODE[mode]
    if env_name not in tasks:
        raise ValueError(
            f"{path}: {mode} actions of {env_name!r}: no such task (absolute actions: "
            f"{sorted(TASKS_BY_MODE[ABSOLUTE])})"
        )
    return tasks[env_name].env_id


def _read_env_args(data: h5py.Group, path: Path) -> dict[str, Any]:
    if "env_args" not in data.attrs:
        raise ValueError(f"{path}: data lacks the attribute 'env_args'")
    try:
        args = json.loads(data.attrs["env_args"])
    except (TypeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: data.attrs['env_args'] is not JSON ({err})") from None
    for key in ("env_name", "type"):
        if key not in args:
            raise ValueError(f"{path}: env_args lacks {key!r}")
    if args["type"] != ROBOSUITE_ENV_TYPE:
        raise ValueError(f"{path}: env_args type {args['type']!r} is not robosuite (1)")
    return args


def _dataset(group: h5py.Group, key: str, where: str, shape: tuple[int, ...]) -> np.ndarray:
    if key not in group:
        present = sorted(group.keys())
        raise ValueError(f"{where} lacks {key!r} (it holds {present})")
    array = np.asarray(group[key][()])
    if array.shape[1:] != shape[1:] or (shape[0] >= 0 and array.shape[0] != shape[0]):
        expected = ("T", *shape[1:]) if shape[0] < 0 else shape
        raise ValueError(f"{where}/{key} must have shape {expected}, got {array.shape}")
    return array


def _read_demo(demo: h5py.Group, spec: TaskSpec, task: RobomimicTask, where: str) -> dict:
    actions = _dataset(demo, "actions", where, (-1, spec.action_dim))
    n = len(actions)
    if n == 0:
        raise ValueError(f"{where} has no samples")
    states = _dataset(demo, "states", where, (n, task.sim_state_dim))
    rewards = _dataset(demo, "rewards", where, (n,))
    if "obs" not in demo:
        raise ValueError(f"{where} lacks 'obs' (it holds {sorted(demo.keys())})")
    obs = np.concatenate(
        [_dataset(demo["obs"], f.name, f"{where}/obs", (n, f.dim)) for f in spec.observation], 1
    )
    if "next_obs" in demo:
        next_obs = np.concatenate(
            [
                _dataset(demo["next_obs"], f.name, f"{where}/next_obs", (n, f.dim))
                for f in spec.observation
            ],
            1,
        )
    else:
        next_obs = obs[np.minimum(np.arange(1, n + 1), n - 1)]
    success = rewards >= 1.0
    last = np.arange(n) == n - 1
    names = [f.name for f in spec.observation]
    offsets = np.cumsum([0, *(f.dim for f in spec.observation)])
    eef = [offsets[names.index(key)] for key in task.eef_keys]
    return {
        "observation": obs,
        "action": actions,
        "state": states,
        "next.observation": next_obs,
        "next.reward": rewards[:, None],
        "next.terminated": (last & success)[:, None],
        "next.truncated": (last & ~success)[:, None],
        "next.is_success": success,
        "next.eef_pos": np.stack([next_obs[:, i : i + 3] for i in eef], 1).reshape(
            n, *eef_shape(task)
        ),
    }


def _write_demo(
    group: h5py.Group,
    spec: TaskSpec,
    columns: dict[str, np.ndarray],
    segment: slice,
    model_file: str,
) -> None:
    n = segment.stop - segment.start
    group.attrs["num_samples"] = n
    group.attrs["model_file"] = model_file
    group.create_dataset("actions", data=columns["action"][segment].astype(np.float64))
    group.create_dataset("states", data=columns["state"][segment])
    group.create_dataset("rewards", data=columns["next.reward"][segment, 0].astype(np.float64))
    group.create_dataset("dones", data=columns["next.done"][segment, 0].astype(np.int64))
    for prefix, column in (("obs", "observation"), ("next_obs", "next.observation")):
        values, start = columns[column][segment].astype(np.float64), 0
        for field in spec.observation:
            part = values[:, start : start + field.dim]
            group.create_dataset(f"{prefix}/{field.name}", data=part)
            start += field.dim


def _valid_demos(n_demos: int) -> set[int]:
    n_valid = round(VALID_FRACTION * n_demos)
    return set(np.random.default_rng(0).permutation(n_demos)[:n_valid].tolist())
