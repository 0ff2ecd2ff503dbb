"""A task's scripted sources side by side (e.g. robomimic's ph ``expert`` and ``mh``).

``python recipes/benchmarks/robomimic_sources.py --envs KP/Lift-v0 [--sources expert mh]
[--episodes 30] [--start-seed 600000]`` runs each scripted source's expert on the same reset
seeds and prints, per task and source: successes of the attempts, episode length (steps of the
task's control period) and end-effector path length (the task's length unit), mean and standard
deviation over the successful episodes, the gripper's closing commands per episode (a re-grasp
closes twice; Transport: both arms' grippers summed), the mean distance of each end-effector
position to the nearest position of the ``expert`` source's path of the same seed (how far the
path leaves the ph path), and wall time per episode; for an expert whose policies name an
``operator`` (the ``mh`` experts), the same per proficiency level.
"""

from __future__ import annotations

import argparse
import os
import time
from collections import defaultdict

import gymnasium as gym
import numpy as np

import kan_policy.envs  # noqa: F401  (registers KP/*)
from kan_policy.envs.dataset_catalog import EXPERT_SOURCE, scripted_sources
from kan_policy.envs.demo_collection import expert_policy_spec, run_episode
from kan_policy.envs.task_registry import TaskSpec, get_task

#: Seeds none of the experts were tuned on, away from the test (100000+) and validation
#: (200000+) seeds.
HELD_OUT_START_SEED = 600000


def gripper_columns(task: TaskSpec) -> list[int]:
    """Indices of the action's gripper commands (one per arm), from the task's action layout."""
    columns, start = [], 0
    for field in task.action:
        if field.name.endswith("gripper"):
            columns.extend(range(start, start + field.dim))
        start += field.dim
    return columns


def closing_commands(actions: np.ndarray, columns: list[int]) -> int:
    """How often the gripper commands ``actions[:, columns]`` switch to closing (+1 closes)."""
    closing = actions[:, columns] > 0
    return int(closing[0].sum() + np.sum(closing[1:] & ~closing[:-1]))


def rollouts(env: gym.Env, source: str, seeds: range) -> list[dict]:
    """One episode of the source's expert per seed: success, length, path, closes, operator.

    All sources of a task run in one env: robosuite draws Lift's cube size when an env is made.
    """
    task = get_task(env.spec.id)
    factory = expert_policy_spec(task.env_id, source).factory
    grippers = gripper_columns(task)
    episodes = []
    for seed in seeds:
        policy = factory(seed)
        start = time.perf_counter()
        success, columns = run_episode(env, policy, seed, task)
        path = columns[f"next.{task.end_effector_key}"]
        operator = getattr(policy, "operator", None)
        episodes.append(
            {
                "success": success,
                "length": len(path),
                "positions": path,
                "path": float(np.linalg.norm(np.diff(path, axis=0), axis=-1).sum()),
                "closes": closing_commands(columns["action"], grippers),
                "seconds": time.perf_counter() - start,
                "group": getattr(operator, "proficiency", "all"),
            }
        )
    return episodes


def deviation(positions: np.ndarray, reference: np.ndarray) -> float:
    """Mean distance of each position ``(T, 3)`` to the nearest one of ``reference`` ``(R, 3)``."""
    gaps = np.linalg.norm(positions[:, None, :] - reference[None, :, :], axis=-1)
    return float(gaps.min(axis=1).mean())


def summary(episodes: list[dict]) -> str:
    """Successes/attempts, length, path, closes and deviation (mean ± std), s/episode."""
    done = [e for e in episodes if e["success"]]
    seconds = np.mean([e["seconds"] for e in episodes])
    text = f"{len(done)}/{len(episodes)} successes"
    columns = (("length", " steps", ".1f"), ("path", "", ".3f"), ("closes", "", ".2f"))
    columns += (("deviation", "", ".4f"),) if done and "deviation" in done[0] else ()
    for key, unit, spec in columns if done else ():
        values = np.array([e[key] for e in done], dtype=float)
        text += f", {key} {values.mean():{spec}} ± {values.std():{spec}}{unit}"
    return f"{text}, {seconds:.2f} s/episode"


def main() -> None:
    """Runs the rollouts and prints one line per task, source and proficiency level."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=["KP/Lift-v0", "KP/Can-v0", "KP/Square-v0"])
    parser.add_argument("--sources", nargs="+", default=None, help="default: all scripted")
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--start-seed", type=int, default=HELD_OUT_START_SEED)
    args = parser.parse_args()
    print(f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, load {os.getloadavg()}")
    seeds = range(args.start_seed, args.start_seed + args.episodes)
    for env_id in args.envs:
        reference = None
        env = gym.make(env_id, disable_env_checker=True)
        for source in args.sources or scripted_sources(env_id):
            episodes = rollouts(env, source, seeds)
            if source == EXPERT_SOURCE:
                reference = episodes
            elif reference is not None:
                for episode, ph in zip(episodes, reference, strict=True):
                    episode["deviation"] = deviation(episode["positions"], ph["positions"])
            print(f"{env_id} {source} (seeds {seeds.start}-{seeds.stop - 1}): {summary(episodes)}")
            groups = defaultdict(list)
            for episode in episodes:
                groups[episode["group"]].append(episode)
            if len(groups) > 1:
                for group, members in groups.items():
                    print(f"  {group}: {summary(members)}")
        env.close()


if __name__ == "__main__":
    main()
