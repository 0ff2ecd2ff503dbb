"""Success rate and speed of the RM65 tasks' scripted experts, and one rendered episode per task.

Example:
    MUJOCO_GL=egl python recipes/benchmarks/rm65_experts.py --episodes 100 --video recipes/results

Runs each task's expert on its test seeds (the paper's evaluation sets) and on ``--episodes``
held-out seeds from 200000 (neither test nor collection seeds) in this process, and prints a
Markdown table. With ``--video DIR`` it also renders the first test episode of each task from
the scene camera into ``DIR/rm65_<task>.mp4`` and a strip of frames into ``DIR/rm65_experts.png``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from kan_policy.envs import get_task, registered_tasks
from kan_policy.envs.demo_collection import expert_policy_spec, run_episode

HELD_OUT_START = 200000
STRIP_FRAMES = 4


def success_rate(env_id: str, seeds: range) -> tuple[float, float, float]:
    """``(success fraction, mean episode steps, wall seconds per episode)`` over ``seeds``."""
    spec = expert_policy_spec(env_id)
    env = gym.make(env_id, disable_env_checker=True)
    successes, steps, start = 0, 0, time.perf_counter()
    for seed in seeds:
        success, columns = run_episode(env, spec.factory(seed), seed)
        successes, steps = successes + success, steps + len(columns["action"])
    wall = (time.perf_counter() - start) / len(seeds)
    env.close()
    return successes / len(seeds), steps / len(seeds), wall


def rendered_episode(env_id: str, seed: int, width: int, height: int) -> list[np.ndarray]:
    """Scene-camera frames of the expert's episode from ``reset(seed=seed)``."""
    env = gym.make(env_id, render_mode="rgb_array", render_width=width, render_height=height)
    expert = expert_policy_spec(env_id).factory(seed)
    obs, _ = env.reset(seed=seed)
    expert.reset(env)
    frames, done = [env.render()], False
    while not done:
        obs, _, terminated, truncated, _ = env.step(expert.act(obs, env))
        frames.append(env.render())
        done = terminated or truncated
    env.close()
    return frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100, help="held-out seeds per task")
    parser.add_argument("--video", type=Path, default=None, help="folder for videos and a strip")
    args = parser.parse_args()
    env_ids = [i for i in registered_tasks() if get_task(i).family == "rm65"]
    print("| task | test seeds | success | held-out seeds | success | steps | s/episode |")
    print("|---|---|---|---|---|---|---|")
    for env_id in env_ids:
        task = get_task(env_id)
        test_rate, _, _ = success_rate(env_id, task.test_seeds)
        held_out = range(HELD_OUT_START, HELD_OUT_START + args.episodes)
        rate, steps, wall = success_rate(env_id, held_out)
        print(
            f"| {env_id} | {len(task.test_seeds)} | {100 * test_rate:.0f} % | {args.episodes} "
            f"| {100 * rate:.0f} % | {steps:.0f} | {wall:.2f} |"
        )
    if args.video is not None:
        from kan_policy.agents.evaluation.video import write_mp4

        strips = []
        for env_id in env_ids:
            task = get_task(env_id)
            frames = rendered_episode(env_id, task.test_start_seed, 320, 240)
            name = task.dataset_name
            write_mp4(np.stack(frames), args.video / f"{name}.mp4", fps=1 / task.control_dt)
            picks = np.linspace(0, len(frames) - 1, STRIP_FRAMES).round().astype(int)
            strips.append(np.concatenate([frames[i] for i in picks], axis=1))
        import cv2

        strip = np.concatenate(strips, axis=0)
        strip = cv2.resize(strip, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(args.video / "rm65_experts.png"), strip[..., ::-1])


if __name__ == "__main__":
    main()
