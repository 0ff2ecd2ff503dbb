"""The scripted kitchen expert: bad subtask lists are refused; subtasks and demos succeed."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from kan_policy.envs import get_task
from kan_policy.envs.demo_collection import expert_policy_spec, run_episode
from kan_policy.envs.kitchen.env import subtask_distance
from kan_policy.envs.kitchen.expert import KitchenExpert
from kan_policy.envs.kitchen.task import (
    ENV_ID,
    EXPERT_SUBTASKS,
    MAX_EPISODE_STEPS,
    SUBTASKS,
    TERMINATE_AFTER,
)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"subtasks": ["toaster"]}, "toaster.*valid"),
        ({"subtasks": ["kettle"]}, "no plan for.*kettle"),
        ({"n_subtasks": 0}, "n_subtasks"),
    ],
)
def test_bad_subtasks_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        KitchenExpert(0, **kwargs)


def test_orders_are_random_and_seeded():
    orders = {KitchenExpert(seed).order for seed in range(20)}
    assert len(orders) > 5 and all(sorted(o) == sorted(EXPERT_SUBTASKS) for o in orders)
    assert {o[0] for o in orders} == {"microwave"}  # it leads (see the expert's docstring)
    fewer = {KitchenExpert(seed, n_subtasks=2).order for seed in range(20)}
    assert all(len(o) == 2 for o in fewer) and any("microwave" not in o for o in fewer)
    assert all(o[0] == "microwave" for o in fewer if "microwave" in o)
    assert KitchenExpert(3).order == KitchenExpert(3).order
    assert expert_policy_spec(ENV_ID).version == KitchenExpert.VERSION


def test_one_subtask_is_completed_smoothly():
    env = gym.make(ENV_ID, terminate_after=1)
    success, columns = run_episode(env, KitchenExpert(0, subtasks=["slide cabinet"]), 0)
    env.close()
    assert success and len(columns["action"]) < 80
    assert np.abs(columns["action"]).max() <= 1.0
    speed = np.linalg.norm(np.diff(columns["next.eef_pos"], axis=0), axis=1) / 0.08
    assert speed.max() < 1.5  # m/s: no jumps (the Franka reaches about 1.7 m/s)


def test_a_knob_is_grasped_and_turned_past_its_threshold():
    env = gym.make(ENV_ID, terminate_after=2)  # the episode goes on after the knob
    expert = KitchenExpert(1, subtasks=["top burner"])
    obs, _ = env.reset(seed=1)
    expert.reset(env)
    steps = 0
    while steps < 80:
        obs, _, terminated, _, info = env.step(expert.act(obs, env))
        steps += 1
        if expert.current is None:  # the plan is over: fingers open, the gripper let go
            break
    env.close()
    assert expert.current is None and info["completed"][1] and not terminated
    # The twist ends 0.2 inside the 0.3 threshold; let go, the knob stays there.
    assert subtask_distance(info["qpos"], "top burner") < 0.15
    assert subtask_distance(info["qpos"], "bottom burner") > 0.8  # the knob below is untouched


@pytest.mark.parametrize("seed", [0, 1])
def test_the_microwave_door_is_swung_open(seed):
    env = gym.make(ENV_ID, terminate_after=1)
    success, columns = run_episode(env, KitchenExpert(seed, subtasks=["microwave"]), seed)
    env.close()
    assert success and columns["next.completed"][-1][SUBTASKS.index("microwave")]
    assert len(columns["action"]) < 80


def test_a_whole_demonstration_succeeds():
    task = get_task(ENV_ID)
    env = gym.make(ENV_ID, **task.demos.env_kwargs)
    expert = KitchenExpert(500001)
    success, columns = run_episode(env, expert, 500001)
    env.close()
    assert len(expert.order) == TERMINATE_AFTER
    assert success and columns["next.num_completed"][-1] == TERMINATE_AFTER
    assert len(columns["action"]) < MAX_EPISODE_STEPS


@pytest.mark.slow
def test_demonstrations_succeed_with_time_to_spare():
    """10 tuning seeds: all complete the 5 subtasks well inside the 280-step limit."""
    task = get_task(ENV_ID)
    env = gym.make(ENV_ID, **task.demos.env_kwargs)
    lengths = []
    for seed in range(500010, 500020):
        success, columns = run_episode(env, KitchenExpert(seed), seed)
        assert success, seed
        lengths.append(len(columns["action"]))
    env.close()
    assert max(lengths) < MAX_EPISODE_STEPS - 20
