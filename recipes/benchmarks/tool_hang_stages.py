"""How far a Tool Hang policy gets: frame assembled, tool hung, on test seeds.

``python recipes/benchmarks/tool_hang_stages.py <run>/snapshots/last.ckpt --episodes 10`` (run:
e.g. ``outputs/dp_c/KP_ToolHang-v0/seed0``) rolls the snapshot out on the first test seeds
(700-step cap, ended at success) and prints per episode the step at which robosuite's
``_check_frame_assembled`` first holds and whether ``_check_tool_on_frame`` holds at the end:
the runner's success alone cannot tell a policy that never lifts the frame from one that fails
only the hang. A diagnostic until Tool Hang declares these two stages in its task outcome (as
Kitchen's ``stages_completed``), which would let the evaluation runner report them.
"""

from __future__ import annotations

import argparse
from collections import deque

import gymnasium as gym
import numpy as np
import torch

from kan_policy.agents.policy_checkpoint import load_policy_snapshot
from kan_policy.envs import get_task
from kan_policy.envs.robomimic.task import TOOL_HANG
from kan_policy.envs.task_registry import flatten_observation

ENV_ID = TOOL_HANG.env_id


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("snapshot", help=f"a policy snapshot trained on {ENV_ID}")
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    torch.set_num_threads(1)
    task = get_task(ENV_ID)
    policy, _ = load_policy_snapshot(args.snapshot, expected_env_id=ENV_ID)
    policy.set_sampling_seed(0)
    env = gym.make(ENV_ID, disable_env_checker=True)
    suite_env = env.unwrapped.robosuite_env
    assembled = hung = 0
    for seed in range(task.test_start_seed, task.test_start_seed + args.episodes):
        obs, _ = env.reset(seed=seed)
        history = deque([flatten_observation(task, obs)] * policy.config.n_obs_steps)
        first_assembled, done = None, False
        while not done:
            _, chunk = policy(torch.as_tensor(np.stack(history), dtype=torch.float32)[None])
            for action in chunk[0].numpy():
                obs, _, terminated, truncated, _ = env.step(action)
                history.append(flatten_observation(task, obs))
                history.popleft()
                if first_assembled is None and suite_env._check_frame_assembled():
                    first_assembled = suite_env.timestep
                done = terminated or truncated
                if done:
                    break
        on_frame = bool(suite_env._check_tool_on_frame())
        assembled += first_assembled is not None
        hung += on_frame
        print(f"seed {seed}: frame assembled at step {first_assembled}, tool on frame {on_frame}")
    env.close()
    print(f"frame assembled in {assembled} of {args.episodes}, tool on frame in {hung}")


if __name__ == "__main__":
    main()
