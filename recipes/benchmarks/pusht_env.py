"""Push-T speed benchmarks on one CPU core.

Each measurement is one function registered in `MEASUREMENTS`; it returns ``{name: value}`` and
prints nothing. Run ``python recipes/benchmarks/pusht_env.py [--only NAME ...] [--steps N]``.

Measurements:
    env_steps_per_s: `gym.make("KP/PushT-v0")` (state obs, with Gymnasium's default wrappers)
        stepped with two action streams: ``uniform`` (random targets in the box, few contacts)
        and ``pushing`` (targets near the block's centre of gravity, contact-heavy). Resets at
        episode end are included in the time. The brief's bar is >= 3,000 steps/s.
    expert_demos_per_min: `PushTExpert` episodes on `KP/PushT-v0` from reset seeds 400000,
        400001, ... (``max(2, steps // 2000)`` episodes): successful demos per minute on this
        one core (``collect_demos --workers 2`` runs two such cores in parallel), success percent
        and mean successful episode length.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import kan_policy.envs  # noqa: F401  (registers KP/*)
from kan_policy.envs.pusht.env import tee_to_world

ENV_ID = "KP/PushT-v0"
_BLOCK_COG_LOCAL = np.array([[0.0, 45.0]])


def _pushing_target(info: dict, noise: np.ndarray) -> np.ndarray:
    pose = info["block_pose"]
    return (tee_to_world(_BLOCK_COG_LOCAL, pose[:2], float(pose[2]))[0] + noise).astype(np.float32)


def _steps_per_second(n_steps: int, action_mode: str, seed: int = 0) -> float:
    env = gym.make(ENV_ID)
    rng = np.random.default_rng(seed)
    uniform = rng.uniform(0, 512, size=(n_steps, 2)).astype(np.float32)
    noise = rng.normal(0.0, 20.0, size=(n_steps, 2))
    _, info = env.reset(seed=seed)
    start = time.perf_counter()
    for i in range(n_steps):
        action = uniform[i] if action_mode == "uniform" else _pushing_target(info, noise[i])
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            _, info = env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return n_steps / elapsed


def measure_env_steps(n_steps: int) -> dict[str, float]:
    """Env steps per second of `KP/PushT-v0` (state obs) for both action streams.

    Args:
        n_steps: Steps per action stream.

    Returns:
        ``{"env_steps_per_s/uniform": float, "env_steps_per_s/pushing": float}`` (steps/s).
    """
    return {
        f"env_steps_per_s/{mode}": _steps_per_second(n_steps, mode)
        for mode in ("uniform", "pushing")
    }


def measure_expert_demos(n_steps: int) -> dict[str, float]:
    """Scripted-expert demonstrations per minute on one core.

    Args:
        n_steps: Work size; ``max(2, n_steps // 2000)`` episodes are run.

    Returns:
        ``{"expert_demos_per_min/1_core": demos/min, "expert_success_percent": %,
        "expert_mean_success_length": steps}``.
    """
    from kan_policy.envs.demo_collection import run_episode
    from kan_policy.envs.pusht.expert import PushTExpert

    env = gym.make(ENV_ID)
    n_episodes = max(2, n_steps // 2000)
    lengths = []
    start = time.perf_counter()
    for seed in range(400000, 400000 + n_episodes):
        success, columns = run_episode(env, PushTExpert(seed=seed), seed)
        if success:
            lengths.append(len(columns["action"]))
    minutes = (time.perf_counter() - start) / 60
    env.close()
    return {
        "expert_demos_per_min/1_core": len(lengths) / minutes,
        "expert_success_percent": 100.0 * len(lengths) / n_episodes,
        "expert_mean_success_length": float(np.mean(lengths)) if lengths else float("nan"),
    }


#: name -> function(n_steps) returning {metric: value}; add new measurements here.
MEASUREMENTS: dict[str, Callable[[int], dict[str, float]]] = {
    "env_steps_per_s": measure_env_steps,
    "expert_demos_per_min": measure_expert_demos,
}


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", choices=sorted(MEASUREMENTS), default=None)
    parser.add_argument("--steps", type=int, default=20_000, help="work size per measurement")
    parser.add_argument("--cpu", type=int, default=0, help="core to pin to (Linux), -1: no pin")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error("--steps must be >= 1")
    if args.cpu >= 0 and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu})
    results: dict[str, float] = {}
    for name in args.only or MEASUREMENTS:
        results.update(MEASUREMENTS[name](args.steps))
    for key, value in results.items():
        print(f"{key}: {value:,.0f}")
    return results


if __name__ == "__main__":
    main()
