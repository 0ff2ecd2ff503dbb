"""Property-based fuzz of every registered ``KP/*`` env: random seeds, in- and out-of-space actions.

Invariants: finite observations inside ``observation_space``, every ``info`` with the keys of
the reset's ``info``, and determinism under the same seed (whatever the env ran before). The
default run is sized to take seconds; ``-m slow`` runs a larger profile. New env families get
the fuzz by being registered under ``KP/``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kan_policy.envs import get_task  # registers the ids
from kan_policy.envs.seeding import SEED_LIMIT
from kan_policy.envs.task_registry import flatten_observation


def fuzzed_env_ids() -> list[str]:
    """Every env id registered under the ``KP/`` namespace (the suite's task list)."""
    return sorted(env_id for env_id in gym.registry if env_id.startswith("KP/"))


def _flat(env: gym.Env, obs) -> np.ndarray:
    """The observation as the flat vector of its task's layout (a dict observation too)."""
    return flatten_observation(get_task(env.spec.id), obs)


def _actions(space: gym.spaces.Box, n: int):
    """Lists of actions: in the box, at its corners, or far outside it (huge finite values)."""
    low, high = float(space.low.min()), float(space.high.max())
    value = st.one_of(
        st.floats(low, high),
        st.sampled_from([low, high]),
        st.floats(-1e308, 1e308, allow_nan=False, allow_infinity=False),
    )
    return st.lists(st.lists(value, min_size=space.shape[0], max_size=space.shape[0]), max_size=n)


def _rollout(env: gym.Env, seed: int, actions: list[list[float]]) -> list[np.ndarray]:
    obs, info = env.reset(seed=seed)
    keys = set(info)
    assert keys, "reset's info is empty"
    observations = [_flat(env, obs)]
    for action in actions:
        assert obs in env.observation_space and np.isfinite(_flat(env, obs)).all(), (obs, action)
        assert set(info) >= keys, set(info)
        obs, _, terminated, truncated, info = env.step(np.asarray(action))
        observations.append(_flat(env, obs))
        if terminated or truncated:
            obs, info = env.reset()
    assert obs in env.observation_space and np.isfinite(_flat(env, obs)).all(), obs
    return observations


def _fuzz(env_id: str, examples: int, steps: int) -> None:
    env = gym.make(env_id)

    @settings(max_examples=examples, deadline=None, suppress_health_check=list(HealthCheck))
    @given(seed=st.integers(0, SEED_LIMIT - 1), actions=_actions(env.action_space, steps))
    def check(seed, actions):
        # The same env twice: a seeded reset must not depend on the episodes before it.
        first = _rollout(env, seed, actions)
        again = _rollout(env, seed, actions)
        for a, b in zip(first, again, strict=True):
            np.testing.assert_array_equal(a, b)

    try:
        check()
    finally:
        env.close()


@pytest.mark.parametrize("env_id", fuzzed_env_ids())
def test_fuzzed_rollouts_keep_the_env_invariants(env_id):
    _fuzz(env_id, examples=15, steps=30)


@pytest.mark.slow
@pytest.mark.parametrize("env_id", fuzzed_env_ids())
def test_fuzzed_rollouts_keep_the_env_invariants_long(env_id):
    _fuzz(env_id, examples=200, steps=300)


@pytest.mark.parametrize("env_id", fuzzed_env_ids())
def test_huge_finite_action_keeps_a_finite_state(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    obs, *_ = env.step(np.resize([1e308, -1e308], env.action_space.shape))
    assert np.isfinite(_flat(env, obs)).all() and obs in env.observation_space


@pytest.mark.parametrize("env_id", [i for i in fuzzed_env_ids() if get_task(i).family == "pusht"])
def test_corner_targets_and_pushes_do_not_push_the_t_out_of_the_space(env_id):
    # The probe that found the escape: alternating corner targets and pushes at the block
    # (88 of 100 such episodes left the space before the T was held inside it).
    env = gym.make(env_id, max_episode_steps=None)
    rng = np.random.default_rng(0)
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        for _ in range(300):
            if rng.random() < 0.5:
                action = rng.choice([0.0, 512.0], size=2)
            else:
                block = env.unwrapped.get_state()[4:6]
                action = np.clip(block + rng.normal(0, 60, 2), 0, 512)
            obs, _, terminated, _, _ = env.step(action)
            assert obs in env.observation_space, (seed, obs)
            if terminated:
                obs, _ = env.reset()
