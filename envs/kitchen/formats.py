"""Import kitchen demonstrations in Diffusion Policy's and D4RL's formats as ``kp:`` datasets.

Both formats hold D4RL's 60-D observation (robot qpos 9, object qpos 21, goal 30; the layout of
``KP/Kitchen-v0``) and the 9-D joint-velocity action per step:

* Diffusion Policy's kitchen arrays (``kitchen_demos_multitask``): ``observations_seq.npy``
  ``(N, T, 60)``, ``actions_seq.npy`` ``(N, T, 9)`` and ``existence_mask.npy`` ``(N, T)`` (1 for
  the steps an episode has, a prefix of each row).
* D4RL-style HDF5 (``kitchen-*-v0.hdf5``): ``observations`` ``(N, 60)``, ``actions`` ``(N, 9)``,
  ``terminals`` and ``timeouts`` ``(N,)``; an episode ends at a step with either flag (rows after
  the last flag form a last episode).

The other columns of the dataset are derived from the observations, as the env defines them:
``next.observation`` is the next row of the same episode (the last row repeats itself: the
formats do not store the final state); ``next.completed`` / ``completion_rank`` /
``num_completed`` / ``is_success`` / ``reward`` apply the completion rule (each subtask's qpos
within ``BONUS_THRESH`` of its goal, sticky, any order) to the next observation's qpos block;
``next.eef_pos`` is the ``end_effector`` site's position by forward kinematics of that
observation's robot qpos; the privileged ``state`` is the observed qpos (30) and the velocity
(29) that `mujoco.mj_differentiatePos` gives between consecutive observations (0 on the last
step). Observations are noisy, so these are estimates of the simulator state.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from kan_policy.envs.dataset_catalog import dataset_name, default_dataset_root
from kan_policy.envs.demo_dataset import DatasetLayout, concat_episodes, write_dataset
from kan_policy.envs.kitchen.task import (
    CONTROL_DT,
    ENV_ID,
    QPOS_DIM,
    TASK,
    TERMINATE_AFTER,
)

OBS_DIM, ACTION_DIM = TASK.obs_dim, TASK.action_dim
LAYOUT_TEXT = (
    f"D4RL's {OBS_DIM}-D kitchen observation (robot qpos 9, object qpos 21, goal 30) and "
    f"{ACTION_DIM}-D joint-velocity actions"
)
DP_FILES = ("observations_seq.npy", "actions_seq.npy", "existence_mask.npy")
D4RL_KEYS = ("observations", "actions", "terminals", "timeouts")


def import_dp_kitchen(
    folder: str | os.PathLike,
    *,
    root: str | os.PathLike | None = None,
    name: str | None = None,
) -> Path:
    """Convert Diffusion Policy's kitchen arrays (``kitchen_demos_multitask``) into a dataset.

    Args:
        folder: Folder with ``observations_seq.npy``, ``actions_seq.npy``, ``existence_mask.npy``.
        root: Dataset root; default :func:`~kan_policy.envs.dataset_catalog.default_dataset_root`.
        name: Dataset name; default ``"kitchen_human"``.

    Returns:
        The dataset directory.

    Raises:
        FileNotFoundError: ``folder`` or one of the files is missing.
        ValueError: An array of another layout (e.g. 59-D gymnasium-robotics observations),
            mismatched shapes, or a mask that is not a non-empty prefix per episode.
    """
    folder = Path(folder)
    missing = [f for f in DP_FILES if not (folder / f).is_file()]
    if missing:
        raise FileNotFoundError(f"{folder}: missing {missing} (Diffusion Policy's kitchen arrays)")
    observations, actions, mask = (np.load(folder / f) for f in DP_FILES)
    _check_layout(observations, actions, folder / DP_FILES[0], batch_dims=2)
    if mask.shape != observations.shape[:2] or actions.shape[:2] != observations.shape[:2]:
        raise ValueError(
            f"{folder}: observations {observations.shape}, actions {actions.shape} and "
            f"existence_mask {mask.shape} must share (N, T)"
        )
    lengths = mask.astype(bool).sum(1)
    prefix = np.arange(mask.shape[1])[None, :] < lengths[:, None]
    if np.any(mask.astype(bool) != prefix) or np.any(lengths == 0):
        raise ValueError(f"{folder}: existence_mask must mark a non-empty prefix of every episode")
    episodes = [(observations[i, :n], actions[i, :n]) for i, n in enumerate(lengths)]
    origin = {"origin": "Diffusion Policy kitchen arrays", "path": str(folder.resolve())}
    return write_imported(episodes, origin, root, name)


def import_d4rl_hdf5(
    file: str | os.PathLike,
    *,
    root: str | os.PathLike | None = None,
    name: str | None = None,
) -> Path:
    """Convert a D4RL-style kitchen HDF5 file into a dataset (see the module doc).

    Raises:
        FileNotFoundError: ``file`` does not exist.
        ValueError: A missing dataset (named), an array of another layout, or mismatched lengths.
    """
    import h5py

    file = Path(file)
    if not file.is_file():
        raise FileNotFoundError(f"D4RL HDF5 file not found: {file}")
    with h5py.File(file, "r") as handle:
        absent = [k for k in D4RL_KEYS if k not in handle]
        if absent:
            raise ValueError(f"{file} lacks the dataset(s) {absent}; a D4RL file has {D4RL_KEYS}")
        observations, actions, terminals, timeouts = (np.asarray(handle[k]) for k in D4RL_KEYS)
    _check_layout(observations, actions, file, batch_dims=1)
    n = len(observations)
    if len(actions) != n or terminals.shape != (n,) or timeouts.shape != (n,):
        raise ValueError(
            f"{file}: observations ({n}), actions ({len(actions)}), terminals "
            f"{terminals.shape} and timeouts {timeouts.shape} must have one length"
        )
    ends = np.flatnonzero(terminals.astype(bool) | timeouts.astype(bool)) + 1
    if len(ends) == 0 or ends[-1] != n:
        ends = np.append(ends, n)
    starts = np.concatenate([[0], ends[:-1]])
    episodes = [(observations[a:b], actions[a:b]) for a, b in zip(starts, ends)]
    return write_imported(
        episodes, {"origin": "D4RL HDF5", "path": str(file.resolve())}, root, name
    )


def _check_layout(
    observations: np.ndarray, actions: np.ndarray, where: Path, batch_dims: int
) -> None:
    shape = ", ".join(("N", "T")[:batch_dims])
    if observations.ndim != batch_dims + 1 or observations.shape[-1] != OBS_DIM:
        hint = (
            " (59 is gymnasium-robotics' FrankaKitchen observation, not D4RL's)"
            if observations.shape[-1:] == (59,)
            else ""
        )
        raise ValueError(
            f"{where}: observations must have shape ({shape}, {OBS_DIM}) "
            f"({LAYOUT_TEXT}), got {observations.shape}{hint}"
        )
    if actions.ndim != batch_dims + 1 or actions.shape[-1] != ACTION_DIM:
        raise ValueError(
            f"{where}: actions must be {ACTION_DIM}-D ({LAYOUT_TEXT}), got {actions.shape}"
        )
    for label, array in (("observations", observations), ("actions", actions)):
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{where}: {label} hold NaN or inf values")


def write_imported(
    episodes: list[tuple[np.ndarray, np.ndarray]],
    origin: dict,
    root: str | os.PathLike | None,
    name: str | None,
) -> Path:
    """Write imported episodes as the ``kp:`` dataset ``ROOT/<name>`` (``kitchen_human``).

    Args:
        episodes: ``(observations, actions)`` per episode: 60-D observations ``(T, 60)``, or
            ``(T + 1, 60)`` with the final one, and actions ``(T, 9)``.
        origin: Metadata fields naming the source.
        root: Dataset root.
        name: Dataset name.
    """
    model_tools = _KitchenKinematics()
    columns = [_episode_columns(obs, act, model_tools) for obs, act in episodes]
    metadata = {
        "env_id": ENV_ID,
        "source": "human",
        **origin,
        "episodes_attempted": len(columns),
        "episodes_succeeded": int(sum(bool(c["next.is_success"][-1]) for c in columns)),
    }
    root = Path(root) if root is not None else default_dataset_root()
    name = name if name is not None else dataset_name(ENV_ID, "human")
    layout = DatasetLayout.of_task(TASK)
    return write_dataset(concat_episodes(columns, layout), metadata, root / name)


class _KitchenKinematics:
    """The kitchen model's forward kinematics and qpos differences (MuJoCo, no simulation)."""

    def __init__(self) -> None:
        import mujoco

        from kan_policy.envs.kitchen.env import EEF_SITE, KitchenEnv

        env = KitchenEnv(robot_noise_ratio=0.0, object_noise_ratio=0.0)
        self.mujoco, self.model = mujoco, env.model
        self.data = mujoco.MjData(self.model)
        self.site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, EEF_SITE)
        env.close()

    def eef_positions(self, qpos: np.ndarray) -> np.ndarray:
        """``end_effector`` positions (T, 3) m of configurations ``qpos`` (T, 30)."""
        out = np.empty((len(qpos), 3))
        for t, q in enumerate(qpos):
            self.data.qpos[:] = q
            self.mujoco.mj_kinematics(self.model, self.data)
            out[t] = self.data.site_xpos[self.site]
        return out

    def velocities(self, qpos: np.ndarray) -> np.ndarray:
        """``(T, 29)`` velocities between consecutive configurations (the last row 0)."""
        out = np.zeros((len(qpos), self.model.nv))
        for t in range(len(qpos) - 1):
            self.mujoco.mj_differentiatePos(self.model, out[t], CONTROL_DT, qpos[t], qpos[t + 1])
        return out


def _episode_columns(
    observation: np.ndarray, action: np.ndarray, kinematics: _KitchenKinematics
) -> dict[str, np.ndarray]:
    from kan_policy.envs.kitchen.env import completions  # MuJoCo: only when importing

    observation = observation.astype(np.float64)
    n = len(action)
    if len(observation) == n + 1:  # the final observation is stored
        observation, following = observation[:-1], observation[1:]
    else:  # the last row repeats itself
        following = observation[np.minimum(np.arange(1, n + 1), n - 1)]
    qpos = observation[:, :QPOS_DIM]
    completed, rank = completions(following[:, :QPOS_DIM])
    count = completed.sum(1)
    new = np.diff(np.concatenate([[0], count]))
    success = count >= TERMINATE_AFTER
    last = np.zeros(n, dtype=bool)
    last[-1] = True
    return {
        "observation": observation,
        "action": action,
        "state": np.concatenate([qpos, kinematics.velocities(qpos)], 1),
        "next.observation": following,
        "next.reward": new[:, None].astype(np.float64),
        "next.terminated": (last & success)[:, None],
        "next.truncated": (last & ~success)[:, None],
        "next.is_success": success,
        "next.num_completed": count.astype(np.int64),
        "next.completed": completed,
        "next.completion_rank": rank,
        "next.eef_pos": kinematics.eef_positions(following[:, :QPOS_DIM]),
    }
