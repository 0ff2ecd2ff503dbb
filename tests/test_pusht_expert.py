"""The scripted Push-T expert: success on seeds it was not tuned on, smoothness, variety."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import kan_policy.envs  # noqa: F401
from kan_policy.envs.pusht.expert import PushTExpert

# Tuning used reset seeds 0..2 and 1000..1059 only; both sets below were never looked at.
QUICK_SEEDS = range(300000, 300010)
HELD_OUT_SEEDS = range(200000, 200100)


def expert_episode(seed: int, env: gym.Env) -> tuple[bool, list[np.ndarray], list[dict]]:
    """Returns (terminated, actions (2,) each, info after each step) of one expert episode."""
    obs, _ = env.reset(seed=seed)
    expert = PushTExpert(seed=seed)
    expert.reset(env)
    actions, infos = [], []
    terminated = truncated = False
    while not (terminated or truncated):
        action = expert.act(obs, env)
        assert action.shape == (2,) and action.dtype == np.float32
        obs, _, terminated, truncated, info = env.step(action)
        actions.append(action)
        infos.append(info)
    return terminated, actions, infos


def run_expert(seed: int, env_id: str = "KP/PushT-v0") -> tuple[bool, np.ndarray, np.ndarray]:
    """Returns (success, actions (T, 2), agent positions (T, 2)) of one episode."""
    terminated, actions, infos = expert_episode(seed, gym.make(env_id))
    agent = np.array([info["agent_pos"] for info in infos])
    return bool(terminated and infos[-1]["is_success"]), np.array(actions), agent


@pytest.fixture(scope="module")
def quick_runs() -> dict[int, tuple[bool, np.ndarray, np.ndarray]]:
    return {s: run_expert(s) for s in QUICK_SEEDS}


def test_quick_success_on_unseen_seeds(quick_runs):
    results = {s: r[0] for s, r in quick_runs.items()}
    assert all(results.values()), f"success per seed {results}"  # the 95 % bar on 10 seeds


@pytest.mark.slow
def test_success_rate_on_100_held_out_seeds():
    results = [run_expert(s)[0] for s in HELD_OUT_SEEDS]
    assert sum(results) >= 95, (
        f"failed seeds {[s for s, r in zip(HELD_OUT_SEEDS, results) if not r]}"
    )


def test_motion_is_smooth_not_jittery(quick_runs):
    # White noise of std s has E|d2 a|^2 = 6 s^2 against E|d a|^2 = 2 s^2 (ratio 3); smooth
    # minimum-jerk motion sampled at 10 Hz has most energy at low frequency (ratio << 1).
    for _, actions, agent in quick_runs.values():
        for path in (actions.astype(np.float64), agent):
            d1 = np.diff(path, axis=0)
            d2 = np.diff(path, n=2, axis=0)
            assert np.sum(d2**2) / np.sum(d1**2) < 0.5


def test_keypoint_env_is_supported():
    env = gym.make("KP/PushTKeypoints-v0")
    obs, _ = env.reset(seed=300000)
    expert = PushTExpert(seed=1)
    expert.reset(env)
    assert obs.shape == (20,) and expert.act(obs, env).shape == (2,)


def test_expert_seed_changes_the_demonstration():
    env = gym.make("KP/PushT-v0")
    first_moves = []
    for expert_seed in range(6):
        obs, _ = env.reset(seed=300001)
        expert = PushTExpert(seed=expert_seed)
        expert.reset(env)
        first_moves.append(np.array([expert.act(obs, env) for _ in range(8)]))
    spread = max(np.abs(m - first_moves[0]).max() for m in first_moves[1:])
    assert spread > 20.0  # px: different pushes/approaches, not just noise

    # ... while a fixed expert seed reproduces itself exactly.
    obs, _ = env.reset(seed=300001)
    again = PushTExpert(seed=0)
    again.reset(env)
    np.testing.assert_array_equal([again.act(obs, env) for _ in range(8)], first_moves[0])


def test_bad_arguments():
    with pytest.raises(ValueError, match="n_candidates"):
        PushTExpert(n_candidates=0)
    with pytest.raises(ValueError, match="tie_margin"):
        PushTExpert(tie_margin=-1)


def test_expert_aims_at_the_envs_termination_coverage():
    # An env that ends episodes later than success (0.95) makes the expert push further: the
    # episode crosses 0.95 (is_success) before its last step and ends above the env's bar.
    aim = 0.98
    env = gym.make("KP/PushTKeypoints-v0", termination_coverage=aim)
    for seed in QUICK_SEEDS[:3]:
        terminated, _, infos = expert_episode(seed, env)
        coverage = [info["coverage"] for info in infos]
        success = [info["is_success"] for info in infos]
        assert terminated and coverage[-1] > aim, (seed, coverage[-5:])
        first = int(np.argmax(success))
        assert coverage[first] > 0.95 and first < len(coverage) - 1  # succeeded earlier
        assert not any(c > aim for c in coverage[:-1])


@pytest.mark.parametrize("bad", [0.9, 1.0, "0.98", True])
def test_termination_coverage_is_validated(bad):
    with pytest.raises(ValueError, match="termination_coverage"):
        gym.make("KP/PushT-v0", termination_coverage=bad)
