"""The scripted Transport expert: registration, its actions, determinism, one solved episode."""

import gymnasium as gym
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kan_policy.envs.robomimic.transport_expert import TransportExpert
from kan_policy.envs.robomimic.waypoints import OPEN, Phase, WaypointTracker
from kan_policy.envs.task_registry import get_task, resolve

TRANSPORT = "KP/Transport-v0"
TEST_SEED = get_task(TRANSPORT).test_start_seed


@pytest.fixture(scope="module")
def env():
    env = gym.make(TRANSPORT)
    yield env
    env.close()


def _actions(env, seed: int, steps: int | None = None) -> tuple[np.ndarray, dict]:
    """The expert's actions of an episode from reset seed ``seed`` (its first ``steps``)."""
    obs, info = env.reset(seed=seed)
    policy = TransportExpert(seed)
    policy.reset(env)
    actions, done = [], False
    while not done and (steps is None or len(actions) < steps):
        actions.append(policy.act(obs, env))
        obs, _, terminated, truncated, info = env.step(actions[-1])
        done = terminated or truncated
    return np.stack(actions), info


def test_the_transport_expert_is_the_tasks_registered_expert():
    expert = resolve(get_task(TRANSPORT).demos.expert)
    assert expert is TransportExpert and isinstance(expert.VERSION, str)


def test_a_ready_condition_holds_the_phase_until_it_is_true():
    ready = {"go": False}
    here = (np.zeros(3), Rotation.identity())
    phases = [
        Phase("wait", lambda env: here, 0.05, OPEN, ready=lambda env: ready["go"]),
        Phase("next", lambda env: here, 0.05, OPEN),
    ]
    tracker = WaypointTracker(phases)
    for _ in range(20):
        tracker.act(*here, None)
    assert tracker.phase.name == "wait"
    ready["go"] = True
    tracker.act(*here, None)
    assert tracker.phase.name == "next"


def test_the_first_50_actions_repeat_for_a_seed_and_are_14_d_normalised(env):
    first, _ = _actions(env, 3, steps=50)
    again, _ = _actions(env, 3, steps=50)
    np.testing.assert_array_equal(first, again)
    assert first.shape == (50, 14) and first.dtype == np.float32
    assert np.abs(first).max() <= 1.0
    assert all(a in env.action_space for a in first)


# one episode of ~370 steps: ~8 s on a loaded core (not slow: under 20 s)
def test_the_expert_solves_a_test_seed_episode(env):
    actions, info = _actions(env, TEST_SEED)
    assert info["is_success"] and len(actions) < get_task(TRANSPORT).max_episode_steps
    assert np.abs(actions).max() <= 1.0
