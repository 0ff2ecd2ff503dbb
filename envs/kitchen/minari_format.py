"""Export ``kp:`` kitchen datasets to Minari and import Minari kitchen datasets (local files only).

The Minari side has the schema of Minari's D4RL kitchen datasets (``D4RL/kitchen/*-v2``): dict
observations ``observation`` ``(T+1, 59)`` (robot qpos 9, robot qvel 9, object qpos 21, object
qvel 20), ``achieved_goal`` and ``desired_goal`` (per subtask name, its qpos entries and goal),
9-D actions, rewards, terminations and truncations. Datasets live under
``MINARI_DATASETS_PATH`` (or ``data_path``); nothing is downloaded.

Export writes the exact simulator state of the ``state`` column (qpos and qvel before each step)
and, as the final observation, the last ``next.observation``'s qpos with the last qvel (the
dataset stores no state after the last step). Import builds D4RL's 60-D observation from
``observation`` (qpos entries) and ``desired_goal`` and derives the other columns as
`kan_policy.envs.kitchen.formats` does (the final observation is the last row's next one).
Requires the ``minari`` package (``pip install minari``).
"""

from __future__ import annotations

import itertools
import os
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from kan_policy.envs.kitchen.formats import ACTION_DIM, write_imported
from kan_policy.envs.kitchen.task import OBJECT_QPOS_DIM, QPOS_DIM, ROBOT_QPOS_DIM, SUBTASKS

NATIVE_OBS_DIM = 59  # gymnasium-robotics' observation: qpos 9 + qvel 9 + object qpos 21 + qvel 20
_ROBOT = slice(0, ROBOT_QPOS_DIM)
_OBJECTS = slice(2 * ROBOT_QPOS_DIM, 2 * ROBOT_QPOS_DIM + OBJECT_QPOS_DIM)  # in the 59-D layout


@contextmanager
def _datasets_path(data_path: str | os.PathLike | None):
    """Points Minari at ``data_path`` (its ``MINARI_DATASETS_PATH``) for the block."""
    previous = os.environ.get("MINARI_DATASETS_PATH")
    if data_path is not None:
        os.environ["MINARI_DATASETS_PATH"] = str(data_path)
    try:
        yield
    finally:
        if data_path is not None:
            if previous is None:
                os.environ.pop("MINARI_DATASETS_PATH", None)
            else:
                os.environ["MINARI_DATASETS_PATH"] = previous


def _native_observation(qpos: np.ndarray, qvel: np.ndarray) -> dict:
    from kan_policy.envs.kitchen.env import OBS_ELEMENT_GOALS, OBS_ELEMENT_INDICES

    flat = np.concatenate(
        [qpos[:, _ROBOT], qvel[:, _ROBOT], qpos[:, ROBOT_QPOS_DIM:], qvel[:, ROBOT_QPOS_DIM:]], 1
    )
    return {
        "observation": flat,
        "achieved_goal": {s: qpos[:, OBS_ELEMENT_INDICES[s]] for s in SUBTASKS},
        "desired_goal": {s: np.tile(OBS_ELEMENT_GOALS[s], (len(qpos), 1)) for s in SUBTASKS},
    }


def export_minari(
    dataset: str | os.PathLike, dataset_id: str, *, data_path: str | os.PathLike | None = None
) -> Path:
    """Write a ``kp:`` ``KP/Kitchen-v0`` dataset as the Minari dataset ``dataset_id``.

    Args:
        dataset: The dataset directory (e.g. ``ROOT/kitchen_expert``).
        dataset_id: Minari id, e.g. ``"kp/kitchen/expert-v0"``.
        data_path: Minari's datasets folder; default ``MINARI_DATASETS_PATH`` (or ``~/.minari``).

    Returns:
        The Minari dataset's folder.

    Raises:
        ValueError: The dataset is not a ``KP/Kitchen-v0`` dataset.
    """
    import minari
    from minari.data_collector import EpisodeBuffer

    from kan_policy.envs.demo_dataset import read_dataset
    from kan_policy.envs.kitchen.env import KitchenEnv
    from kan_policy.envs.kitchen.task import ENV_ID

    rows, metadata = read_dataset(dataset)
    if metadata.get("env_id") != ENV_ID:
        raise ValueError(f"{dataset} holds {metadata.get('env_id')!r} data, not {ENV_ID!r}")
    flat = rows.flatten_keys(".")
    starts = np.cumsum([0, *metadata["episode_lengths"]])
    buffers = []
    for episode, (a, b) in enumerate(itertools.pairwise(starts)):
        state = flat["state"][a:b].numpy()
        final_qpos = flat["next.observation"][b - 1 : b, :QPOS_DIM].numpy().astype(np.float64)
        qpos = np.concatenate([state[:, :QPOS_DIM], final_qpos])
        qvel = np.concatenate([state[:, QPOS_DIM:], state[-1:, QPOS_DIM:]])
        buffers.append(
            EpisodeBuffer(
                id=episode,
                observations=_native_observation(qpos, qvel),
                actions=flat["action"][a:b].numpy(),
                rewards=flat["next.reward"][a:b, 0].numpy().tolist(),
                terminations=flat["next.terminated"][a:b, 0].numpy().tolist(),
                truncations=flat["next.truncated"][a:b, 0].numpy().tolist(),
                infos={},
            )
        )
    env = KitchenEnv(obs_type="dict")
    spaces = {"observation_space": env.observation_space, "action_space": env.action_space}
    env.close()
    with _datasets_path(data_path):
        created = minari.create_dataset_from_buffers(
            dataset_id,
            buffers,
            algorithm_name=str(metadata.get("expert", metadata.get("source"))),
            description=f"kan-policy {metadata.get('source')} demonstrations of {ENV_ID}",
            **spaces,
        )
        return Path(created.spec.data_path).parent


def import_minari(
    dataset_id: str,
    *,
    data_path: str | os.PathLike | None = None,
    root: str | os.PathLike | None = None,
    name: str | None = None,
) -> Path:
    """Convert a local Minari kitchen dataset (D4RL kitchen schema) into a ``kp:`` dataset.

    Args:
        dataset_id: Minari id of a dataset under ``data_path``.
        data_path: Minari's datasets folder; default ``MINARI_DATASETS_PATH``.
        root: Dataset root of the ``kp:`` dataset.
        name: Its name; default ``"kitchen_human"``.

    Raises:
        ValueError: Observations that are not the 59-D dict layout, or actions not 9-D.
    """
    import minari

    from kan_policy.envs.kitchen.env import d4rl_goal

    with _datasets_path(data_path):
        dataset = minari.load_dataset(dataset_id)
        episodes = []
        for episode in dataset.iterate_episodes():
            obs = episode.observations
            if not isinstance(obs, dict) or np.shape(obs.get("observation"))[-1:] != (
                NATIVE_OBS_DIM,
            ):
                raise ValueError(
                    f"Minari {dataset_id}: observations must be dicts with a {NATIVE_OBS_DIM}-D "
                    "'observation' (robot qpos 9, qvel 9, object qpos 21, qvel 20) and "
                    "'desired_goal'"
                )
            if np.shape(episode.actions)[-1:] != (ACTION_DIM,):
                raise ValueError(
                    f"Minari {dataset_id}: actions must be {ACTION_DIM}-D, "
                    f"got {np.shape(episode.actions)}"
                )
            flat = np.asarray(obs["observation"], dtype=np.float64)
            goal = d4rl_goal(tuple(s for s in SUBTASKS if s in obs["desired_goal"]))
            qpos = np.concatenate([flat[:, _ROBOT], flat[:, _OBJECTS]], 1)
            d4rl = np.concatenate([qpos, np.tile(goal, (len(qpos), 1))], 1)
            episodes.append((d4rl, np.asarray(episode.actions)))
    origin = {"origin": f"Minari {dataset_id}"}
    return write_imported(episodes, origin, root, name)
