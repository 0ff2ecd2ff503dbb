"""robomimic env speed and scripted-expert success, on one CPU core.

``python recipes/benchmarks/robomimic_env.py [--envs KP/Lift-v0 ...] [--steps 300]
[--episodes 50] [--start-seed S]`` prints, per task (default: every robomimic task with a
scripted expert):

* step rate of raw robosuite (``robosuite.make`` with the env's own kwargs) and of
  ``gym.make(env_id)`` (the wrapper plus Gymnasium's default wrappers) under the same uniform
  random actions, measured in alternating rounds in one process (so machine load hits both
  alike), and the wrapper's overhead per step;
* the task's scripted expert on ``--episodes`` reset seeds from ``--start-seed`` (the task's
  test seeds by default; the experts were tuned on other seeds): success rate, mean episode length
  in steps and wall time per episode.
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np

import kan_policy.envs  # noqa: F401  (registers KP/*)
from kan_policy.envs import get_task
from kan_policy.envs.robomimic.env import make_robosuite_env, robosuite_kwargs
from kan_policy.envs.robomimic.task import ABS_TASKS, TASKS
from kan_policy.envs.task_registry import resolve

ROUNDS = 5


def step_rates(env_id: str, n_steps: int, seed: int = 0) -> dict[str, float]:
    """Steps per second of raw robosuite and of the Gymnasium env (medians of the rounds)."""
    env = gym.make(env_id, max_episode_steps=None, disable_env_checker=True)
    unwrapped = env.unwrapped
    raw = make_robosuite_env(
        **robosuite_kwargs(unwrapped.task.env_name, action_mode=unwrapped.action_mode)
    )
    space = env.action_space  # absolute-pose ids: targets inside their box, as a policy's
    shape = (n_steps, *space.shape)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(space.low, space.high, size=shape).astype(np.float32)
    rates: dict[str, list[float]] = {"raw": [], "wrapped": []}
    for round_index in range(ROUNDS):
        order = ("raw", "wrapped") if round_index % 2 == 0 else ("wrapped", "raw")
        for name in order:
            if name == "raw":
                raw.reset()
                step = raw.step
            else:
                env.reset(seed=seed)
                step = env.step
            start = time.perf_counter()
            for action in actions:
                step(action)
            rates[name].append(n_steps / (time.perf_counter() - start))
    env.close()
    raw.close()
    medians = {name: float(np.median(values)) for name, values in rates.items()}
    medians["overhead_percent"] = 100.0 * (medians["raw"] / medians["wrapped"] - 1.0)
    return medians


def expert_success(env_id: str, episodes: int, start_seed: int) -> dict[str, float]:
    """Success rate, mean length and wall time per episode of the task's scripted expert."""
    task = get_task(env_id)
    expert = resolve(task.demos.expert)
    env = gym.make(env_id, disable_env_checker=True)
    successes, lengths = 0, []
    start = time.perf_counter()
    for seed in range(start_seed, start_seed + episodes):
        obs, _ = env.reset(seed=seed)
        policy = expert(seed)
        policy.reset(env)
        terminated = truncated = False
        steps = 0
        while not (terminated or truncated):
            obs, _, terminated, truncated, _ = env.step(policy.act(obs, env))
            steps += 1
        successes += bool(terminated)
        lengths.append(steps)
    elapsed = time.perf_counter() - start
    env.close()
    return {
        "success_percent": 100.0 * successes / episodes,
        "mean_length": float(np.mean(lengths)),
        "s_per_episode": elapsed / episodes,
    }


def main() -> None:
    """Runs the measurements and prints one line per task and measurement."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    tasks = [*TASKS.values(), *ABS_TASKS.values()]
    with_expert = [t.env_id for t in tasks if get_task(t.env_id).demos.expert is not None]
    parser.add_argument("--envs", nargs="+", default=with_expert)
    parser.add_argument("--steps", type=int, default=300, help="steps per step-rate round")
    parser.add_argument("--episodes", type=int, default=50, help="expert episodes (0: skip)")
    parser.add_argument(
        "--start-seed", type=int, default=None, help="first reset seed (default: the test seeds)"
    )
    args = parser.parse_args()
    print(f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, load {os.getloadavg()}")
    for env_id in args.envs:
        rates = step_rates(env_id, args.steps)
        print(
            f"{env_id}: raw robosuite {rates['raw']:.1f} steps/s, env {rates['wrapped']:.1f} "
            f"steps/s, wrapper overhead {rates['overhead_percent']:+.1f} %"
        )
        if args.episodes:
            start_seed = args.start_seed
            if start_seed is None:
                start_seed = get_task(env_id).test_start_seed
            result = expert_success(env_id, args.episodes, start_seed)
            print(
                f"{env_id}: expert {result['success_percent']:.0f} % of {args.episodes} "
                f"(seeds {start_seed}+), mean length {result['mean_length']:.1f} steps, "
                f"{result['s_per_episode']:.2f} s/episode"
            )


if __name__ == "__main__":
    main()
