"""Import Diffusion Policy's public Push-T demonstrations (``pusht_cchi_v7_replay.zarr``).

DP's replay buffer stores per step ``data/state (N, 5)`` ``[agent x, agent y, block x, block y,
block angle]``, ``data/action (N, 2)``, ``data/keypoint (N, 9, 2)`` (DP's 9 block keypoints),
``data/n_contacts`` and ``meta/episode_ends`` (exclusive cumulative episode ends). This module
converts it into the project's dataset format (:mod:`kan_policy.envs.demo_dataset`):

* ``observation``: ``state`` for ``KP/PushT-v0``; ``keypoint.reshape(18) ++ state[:2]`` for
  ``KP/PushTKeypoints-v0``, as DP's low-dim Push-T. These are DP's keypoints, not the ones
  ``KP/PushTKeypoints-v0`` computes (see ``kan_policy.envs.pusht.keypoints``).
* ``next.observation`` / ``next.agent_pos``: the next row of the same episode; the last row of an
  episode repeats its own values (DP does not store the final state).
* ``next.coverage`` / ``next.reward`` / ``next.is_success``: recomputed from the next state with
  the env's coverage (``block_goal_coverage``); on the last row of each episode
  ``next.terminated`` is ``is_success`` and ``next.truncated`` its negation.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import zarr

from kan_policy.envs.dataset_catalog import dataset_name, default_dataset_root
from kan_policy.envs.demo_dataset import concat_episodes, write_dataset
from kan_policy.envs.pusht.env import SUCCESS_THRESHOLD, block_goal_coverage

_OBS_TYPES = {"KP/PushT-v0": "state", "KP/PushTKeypoints-v0": "keypoints"}


def import_pusht_zarr(
    zarr_path: str | os.PathLike,
    *,
    env_id: str = "KP/PushT-v0",
    root: str | os.PathLike | None = None,
    name: str | None = None,
) -> Path:
    """Convert a DP Push-T zarr replay buffer into a ``kp:`` dataset.

    Args:
        zarr_path: Path of ``pusht_cchi_v7_replay.zarr`` (zarr format 2 or 3).
        env_id: ``"KP/PushT-v0"`` (5-D state observations) or ``"KP/PushTKeypoints-v0"`` (20-D).
        root: Dataset root; default :func:`~kan_policy.envs.dataset_catalog.default_dataset_root`.
        name: Dataset name; default ``dataset_name(env_id, "human")`` (e.g. ``"pusht_human"``).

    Returns:
        The dataset directory; load it with ``load_dataset("kp:<name>", root=root)``.

    Raises:
        FileNotFoundError: ``zarr_path`` does not exist.
        ValueError: Unknown ``env_id``; a required array is missing (named in the message) or
            has the wrong shape; ``episode_ends`` is not increasing or does not end at ``N``.
    """
    if env_id not in _OBS_TYPES:
        raise ValueError(f"env_id must be one of {sorted(_OBS_TYPES)}, got {env_id!r}")
    zarr_path = Path(zarr_path)
    if not zarr_path.exists():
        raise FileNotFoundError(f"zarr replay buffer not found: {zarr_path}")
    group = zarr.open_group(str(zarr_path), mode="r")
    required = ["data/state", "data/action", "meta/episode_ends"]
    if _OBS_TYPES[env_id] == "keypoints":
        required.append("data/keypoint")
    arrays = {key: _read_array(group, key, zarr_path) for key in required}

    state = arrays["data/state"].astype(np.float64)
    n = len(state)
    expected_shapes = {"data/state": (n, 5), "data/action": (n, 2), "data/keypoint": (n, 9, 2)}
    for key, shape in expected_shapes.items():
        if key in arrays and arrays[key].shape != shape:
            raise ValueError(
                f"{zarr_path}: {key!r} must have shape {shape}, got {arrays[key].shape}"
            )
    ends = arrays["meta/episode_ends"].astype(np.int64).reshape(-1)
    if len(ends) == 0 or np.any(np.diff(np.concatenate([[0], ends])) <= 0) or ends[-1] != n:
        raise ValueError(
            f"{zarr_path}: 'meta/episode_ends' must be strictly increasing exclusive ends "
            f"finishing at N={n}, got {ends[:5]}...{ends[-3:]}"
        )

    if _OBS_TYPES[env_id] == "state":
        observation = state
    else:
        observation = np.concatenate([arrays["data/keypoint"].reshape(n, 18), state[:, :2]], 1)
    starts = np.concatenate([[0], ends[:-1]])
    episodes = [
        _episode(observation[a:b], arrays["data/action"][a:b], state[a:b])
        for a, b in zip(starts, ends)
    ]
    metadata = {
        "env_id": env_id,
        "source": "human",
        "origin": "Diffusion Policy pusht_cchi_v7_replay.zarr",
        "zarr_path": str(zarr_path.resolve()),
        "obs_type": _OBS_TYPES[env_id],
        "episodes_attempted": len(episodes),
        "episodes_succeeded": int(sum(bool(e["next.is_success"][-1]) for e in episodes)),
    }
    root = Path(root) if root is not None else default_dataset_root()
    name = name if name is not None else dataset_name(env_id, "human")
    return write_dataset(concat_episodes(episodes), metadata, root / name)


def _read_array(group: zarr.Group, key: str, zarr_path: Path) -> np.ndarray:
    try:
        return np.asarray(group[key][...])
    except KeyError as err:
        raise ValueError(f"{zarr_path} lacks the required array {key!r}") from err


def _episode(observation: np.ndarray, action: np.ndarray, state: np.ndarray) -> dict:
    """Per-episode columns; the step after the last one repeats the last row."""
    next_index = np.minimum(np.arange(1, len(state) + 1), len(state) - 1)
    next_state = state[next_index]
    coverage = np.array([block_goal_coverage(s[2:5]) for s in next_state])
    success = coverage > SUCCESS_THRESHOLD
    last = np.zeros(len(state), dtype=bool)
    last[-1] = True
    return {
        "observation": observation,
        "action": action,
        "state": state,
        "next.observation": observation[next_index],
        "next.reward": np.clip(coverage / SUCCESS_THRESHOLD, 0.0, 1.0)[:, None],
        "next.terminated": (last & success)[:, None],
        "next.truncated": (last & ~success)[:, None],
        "next.coverage": coverage,
        "next.is_success": success,
        "next.agent_pos": next_state[:, :2],
    }
