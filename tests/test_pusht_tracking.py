"""Feed-forward targets for Push-T's PD-driven agent."""

from __future__ import annotations

import numpy as np
import pytest

from kan_policy.envs.pusht.env import PushTEnv
from kan_policy.envs.pusht.tracking import tracking_targets


def min_jerk(start, end, n):
    tau = np.arange(1, n + 1)[:, None] / n
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    return np.asarray(start) + s * (np.asarray(end) - np.asarray(start))


def executed(env, targets):
    """Agent positions after each target."""
    out = []
    for target in targets:
        env.simulate(target)
        out.append(np.array(env._agent.position))
    return np.array(out)


def fresh_env(agent=(100.0, 100.0), block=(400.0, 400.0, 0.0), velocity=(0.0, 0.0)):
    env = PushTEnv()
    env.reset(seed=0)
    env.set_state(np.array([*agent, *velocity, *block, 0.0, 0.0, 0.0]))
    return env


def test_exact_tracking_without_smoothing_even_while_pushing():
    # The agent is kinematic: contacts never act on it, so the linear model is exact mid-push.
    env = fresh_env(agent=(256.0, 440.0), block=(256.0, 300.0, 0.0), velocity=(30.0, -50.0))
    desired = min_jerk((256.0, 440.0), (270.0, 330.0), 12)
    targets = tracking_targets(desired, np.array([256.0, 440.0]), np.array([30.0, -50.0]), None, 0)
    positions = executed(env, targets)
    np.testing.assert_allclose(positions, desired, atol=1e-6)
    assert np.linalg.norm(env.get_state()[4:6] - [256.0, 300.0]) > 10  # the block was pushed


def test_smoothed_targets_remove_most_of_the_pd_lag():
    desired = min_jerk((100.0, 100.0), (350.0, 180.0), 10)  # fast: up to ~47 px per step
    lag_direct = np.linalg.norm(executed(fresh_env(), desired) - desired, axis=1).max()
    targets = tracking_targets(desired, np.array([100.0, 100.0]), np.zeros(2))
    lag_tracked = np.linalg.norm(executed(fresh_env(), targets) - desired, axis=1).max()
    assert lag_direct > 40.0
    assert lag_tracked < lag_direct / 3


def test_previous_targets_make_a_smooth_join():
    desired = min_jerk((100.0, 100.0), (100.0, 300.0), 8)
    previous = np.array([[100.0, 100.0], [100.0, 100.0]])
    joined = np.vstack([previous, tracking_targets(desired, previous[-1], np.zeros(2), previous)])
    free = np.vstack([previous, tracking_targets(desired, previous[-1], np.zeros(2))])
    kink = lambda seq: np.linalg.norm(np.diff(seq, 2, axis=0)[:2], axis=1).max()  # noqa: E731
    assert kink(joined) < 0.5 * kink(free)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"desired": np.zeros((4, 3))}, "desired"),
        ({"desired": np.zeros((0, 2))}, "desired"),
        ({"desired": np.zeros((300, 2))}, "at most"),
        ({"previous": np.zeros(2)}, "previous"),
        ({"smoothing": -1.0}, "smoothing"),
        ({"smoothing": float("nan")}, "smoothing"),
    ],
)
def test_bad_input_raises(kwargs, match):
    args = {"desired": np.zeros((4, 2)), "position": np.zeros(2), "velocity": np.zeros(2)}
    with pytest.raises(ValueError, match=match):
        tracking_targets(**{**args, **kwargs})
