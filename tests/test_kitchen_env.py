"""KP/Kitchen-v0: the 60-D layout against the simulator, the completion rule, the spec docstring."""

from __future__ import annotations

import inspect
import re
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from gymnasium_robotics.envs.franka_kitchen.kitchen_env import (
    BONUS_THRESH,
    OBS_ELEMENT_GOALS,
    OBS_ELEMENT_INDICES,
)
from torchrl.envs.utils import check_env_specs

from kan_policy.envs import get_task
from kan_policy.envs.kitchen.env import KitchenEnv, subtasks_done
from kan_policy.envs.kitchen.task import ENV_ID, SUBTASKS

NOISELESS = {"robot_noise_ratio": 0.0, "object_noise_ratio": 0.0}


@pytest.fixture(scope="module")
def env():
    env = KitchenEnv(**NOISELESS)
    yield env
    env.close()


def _set_objects(env: KitchenEnv, values: dict[int, float]) -> None:
    """Puts object joints (qpos index -> value) into the simulator, at rest."""
    qpos, qvel = env.data.qpos.copy(), np.zeros(env.model.nv)
    for index, value in values.items():
        qpos[index] = value
    env.sim.robot_env.set_state(qpos, qvel)


def _completing_state(env: KitchenEnv, subtask: str, inside: bool) -> dict[int, float]:
    """Object qpos 0.2 (inside) or 0.4 (outside) qpos units from the subtask's goal.

    The offset moves the entry farthest from its goal at the start back towards its start
    value, so the state stays within the joint ranges (and the kettle on the stove).
    """
    indices, goal = OBS_ELEMENT_INDICES[subtask], OBS_ELEMENT_GOALS[subtask]
    start = env.sim.robot_env.init_qpos[indices]
    entry = int(np.argmax(np.abs(start - goal)))
    offset = np.zeros(len(indices))
    offset[entry] = np.sign(start[entry] - goal[entry]) * (0.2 if inside else 0.4)
    return dict(zip(indices.tolist(), (goal + offset).tolist()))


# --- the 60-D layout ----------------------------------------------------------------------
def _layout_rows():
    doc = KitchenEnv.__doc__
    section = doc[doc.index('`obs_type="d4rl"`') : doc.index("Noise, drawn")]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.strip().startswith("|") and re.fullmatch(r"\d+(-\d+)?", cells[0]):
            first, _, last = cells[0].partition("-")
            source = re.fullmatch(r"(qpos|goal)\[(\d+):(\d+)\]", cells[2])
            assert source, cells
            span = slice(int(first), int(last or first) + 1)
            rows.append((span, cells[1], source.group(1), slice(int(source[2]), int(source[3]))))
    return rows


def test_every_block_of_the_60d_observation_is_the_simulators_qpos_or_the_goal(env):
    rows = _layout_rows()
    assert [r[0].start for r in rows] == [0] + [r[0].stop for r in rows[:-1]]
    assert rows[-1][0].stop == 60 == env.observation_space.shape[0]
    assert get_task(ENV_ID).obs_dim == 60
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=0)
    for _ in range(3):
        obs, *_, info = env.step(rng.uniform(-1, 1, 9))
    goal = np.zeros(30)
    for name in SUBTASKS:
        goal[OBS_ELEMENT_INDICES[name]] = OBS_ELEMENT_GOALS[name]
    joint_at = {env.model.jnt_qposadr[j]: env.model.joint(j).name for j in range(env.model.njnt)}
    for span, what, source, index in rows:
        assert span.stop - span.start == index.stop - index.start, what
        expected = env.data.qpos[index] if source == "qpos" else goal[index]
        np.testing.assert_array_equal(obs[span], expected, err_msg=what)
        if source == "qpos":
            np.testing.assert_array_equal(info["qpos"][index], env.data.qpos[index])
            for address in range(max(index.start, 9), index.stop):  # object joints by name
                if address in joint_at:
                    assert joint_at[address] in what, (address, joint_at[address], what)


def test_observation_noise_has_the_documented_size():
    noisy = KitchenEnv()
    obs, info = noisy.reset(seed=3)
    robot_noise = obs[:9] - info["qpos"][:9]
    object_noise = obs[9:30] - info["qpos"][9:]
    assert 0 < np.abs(robot_noise).max() <= 0.1 * 0.1
    assert 0 < np.abs(object_noise).max() <= 0.0005 * 0.1
    np.testing.assert_array_equal(obs[30:], noisy._goal)
    noisy.close()


def test_dict_observation_is_gymnasium_roboticss():
    native = KitchenEnv(obs_type="dict", **NOISELESS)
    obs, info = native.reset(seed=0)
    assert obs in native.observation_space and obs["observation"].shape == (59,)
    np.testing.assert_array_equal(obs["observation"][:9], info["qpos"][:9])
    np.testing.assert_array_equal(obs["observation"][18:39], info["qpos"][9:])
    np.testing.assert_array_equal(obs["desired_goal"]["kettle"], OBS_ELEMENT_GOALS["kettle"])
    native.close()


# --- the completion rule ------------------------------------------------------------------
@pytest.mark.parametrize("subtask", SUBTASKS)
def test_a_subtask_completes_exactly_when_its_qpos_is_within_bonus_thresh(env, subtask):
    for inside in (False, True):
        env.reset(seed=0)
        _set_objects(env, _completing_state(env, subtask, inside))
        _, reward, _, _, info = env.step(np.zeros(9))
        index = SUBTASKS.index(subtask)
        distance = np.linalg.norm(
            info["qpos"][OBS_ELEMENT_INDICES[subtask]] - OBS_ELEMENT_GOALS[subtask]
        )
        assert (distance < BONUS_THRESH) == inside, distance  # the state stayed where it was put
        assert info["completed"][index] == inside and reward == float(inside)
        # gymnasium-robotics' own bookkeeping of the same step agrees.
        assert (subtask in env.sim.episode_task_completions) == inside
        np.testing.assert_array_equal(info["completed"], subtasks_done(info["qpos"]))


def test_completions_are_sticky_ranked_in_order_and_terminate_at_five(env):
    env.reset(seed=0)
    order = ["microwave", "slide cabinet", "light switch", "kettle"]
    for k, subtask in enumerate(order, start=1):
        _set_objects(env, _completing_state(env, subtask, True))
        _, _, terminated, _, info = env.step(np.zeros(9))
        assert info["num_completed"] == k and not terminated and not info["is_success"]
        assert info["completed_tasks"] == tuple(order[:k])
    _set_objects(env, {22: 0.0})  # close the microwave again: it stays completed
    _, _, _, _, info = env.step(np.zeros(9))
    assert info["completed"][SUBTASKS.index("microwave")]
    assert info["completion_rank"][SUBTASKS.index("slide cabinet")] == 2
    _set_objects(env, _completing_state(env, "hinge cabinet", True))
    _, reward, terminated, _, info = env.step(np.zeros(9))
    assert terminated and info["is_success"] and info["num_completed"] == 5 and reward == 1.0
    assert get_task(ENV_ID).episode_outcome(
        {k: np.asarray(info[k])[None] for k in info if k in ("is_success", "num_completed")}
    ).score == pytest.approx(5 / 7)
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(9))


def test_all_seven_option_and_inactive_subtasks():
    seven = KitchenEnv(terminate_after=7, subtasks=SUBTASKS, **NOISELESS)
    assert seven.terminate_after == 7
    two = KitchenEnv(subtasks=("kettle", "microwave"), terminate_after=1, **NOISELESS)
    obs, _ = two.reset(seed=0)
    np.testing.assert_array_equal(obs[30 + 22], -0.75)
    assert obs[30 + 19] == 0.0  # the slide cabinet is not a goal
    _set_objects(two, _completing_state(two, "slide cabinet", True))
    _, _, terminated, _, info = two.step(np.zeros(9))
    assert not terminated and info["num_completed"] == 0
    seven.close()
    two.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"subtasks": ("microwave", "toaster")}, "toaster.*valid.*bottom burner"),
        ({"subtasks": "microwave"}, "sequence"),
        ({"subtasks": ("kettle", "kettle")}, "repeat"),
        ({"terminate_after": 8}, "terminate_after"),
        ({"subtasks": ("kettle",), "terminate_after": 2}, r"1\.\.1"),
        ({"obs_type": "pixels"}, "d4rl"),
        ({"robot_noise_ratio": -1.0}, "robot_noise_ratio"),
        ({"render_size": (0, 10)}, "render_size"),
    ],
)
def test_bad_arguments_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        KitchenEnv(**kwargs)


# --- actions, seeding, checks -------------------------------------------------------------
@pytest.mark.parametrize(
    ("action", "message"),
    [(np.zeros(8), r"shape \(9,\)"), (np.full(9, np.nan), "finite"), ([[0.0] * 9], "shape")],
)
def test_bad_actions_raise_naming_the_layout(env, action, message):
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


def test_huge_actions_are_clipped_to_the_box(env):
    huge = np.array([1e308, -1e308, 5.0, -3.0, 0.5, 1e9, -1e9, 2.0, -2.0])
    env.reset(seed=0)
    first = env.step(huge)[0]
    env.reset(seed=0)
    np.testing.assert_array_equal(first, env.step(np.clip(huge, -1, 1))[0])


def test_reset_is_deterministic_under_a_seed():
    a, b = KitchenEnv(), KitchenEnv()
    actions = np.random.default_rng(1).uniform(-1, 1, (5, 9))
    for env in (a, b):
        env.reset(seed=7)
    for action in actions:
        np.testing.assert_array_equal(a.step(action)[0], b.step(action)[0])
    np.testing.assert_array_equal(a.reset()[0], b.reset()[0])  # unseeded: drawn from the last
    assert not np.array_equal(a.reset(seed=7)[0], a.reset(seed=8)[0])
    with pytest.raises(ValueError, match="seed"):
        a.reset(seed=-1)
    a.close()
    b.close()


def test_gymnasium_check_env_passes():
    env = gym.make(ENV_ID, disable_env_checker=True)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_torchrl_specs_pass_check_env_specs():
    from kan_policy.envs import make_env

    env = make_env(ENV_ID, seed=0, n_obs_steps=2)
    check_env_specs(env)
    rollout = env.rollout(3)
    assert rollout["next", "eef_pos"].shape == (3, 3)
    assert rollout["next", "completed"].dtype == torch.bool
    env.close()


def test_registered_entry():
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == 280 == get_task(ENV_ID).max_episode_steps
    assert env.unwrapped.sim.robot_env.dt == pytest.approx(get_task(ENV_ID).control_dt)
    assert set(SUBTASKS) == set(OBS_ELEMENT_GOALS)
    env.close()


def test_import_is_lazy_and_fast():
    code = (
        "import sys, time\n"
        "start = time.perf_counter()\n"
        "import kan_policy.envs\n"
        "elapsed = time.perf_counter() - start\n"
        "heavy = [m for m in ('gymnasium_robotics', 'mujoco') if m in sys.modules]\n"
        "assert heavy == [], heavy\n"
        "from kan_policy.envs import get_task\n"
        "assert get_task('KP/Kitchen-v0').obs_dim == 60\n"
        "print(elapsed)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, timeout=120, capture_output=True)
    assert float(out.stdout) < 5.0


@pytest.mark.slow
def test_render_gives_a_frame():
    env = KitchenEnv(render_mode="rgb_array", render_size=(48, 64))
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 5
    env.close()


# --- the docstring is the spec --------------------------------------------------------------
def _section(title, end):
    doc = KitchenEnv.__doc__
    start = doc.index(title)
    return doc[start : doc.index(end, start)]


def test_docstring_subtask_table_is_gymnasium_roboticss():
    rows = {}
    for line in _section("## Description", "## Action Space").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.strip().startswith("|") and cells[0] in SUBTASKS:
            rows[cells[0]] = cells
    assert list(rows) == list(SUBTASKS)
    for name, (_, indices, goal, _) in rows.items():
        first, _, last = indices.replace(",", "-").partition("-")
        expected = OBS_ELEMENT_INDICES[name]
        assert (int(first), int(last.split("-")[-1].strip() or first)) == (
            expected[0],
            expected[-1],
        )
        np.testing.assert_allclose([float(v) for v in goal.split(",")], OBS_ELEMENT_GOALS[name])
    assert f"= {BONUS_THRESH}" in KitchenEnv.__doc__


def test_docstring_spaces_and_arguments_match():
    doc = KitchenEnv.__doc__
    env = KitchenEnv(**NOISELESS)
    for text, space in (
        (_section("## Action Space", "## Observation Space"), env.action_space),
        (_section("## Observation Space", "Noise, drawn"), env.observation_space),
    ):
        match = re.search(r"`Box\(([-\w.]+), ([-\w.]+), \((\d+),\), (\w+)\)`", text)
        assert match, text
        assert (float(match[1]), float(match[2])) == (space.low.min(), space.high.max())
        assert ((int(match[3]),), np.dtype(match[4])) == (space.shape, space.dtype)
    for section in ("Rewards", "Success Criteria", "Info", "Starting State", "Episode End"):
        assert f"## {section}" in doc
    assert f"TimeLimit({get_task(ENV_ID).max_episode_steps})" in doc
    info = env.reset(seed=0)[1]
    for key in info:
        assert f"`{key}`" in _section("## Info", "## Starting State"), key
    args = _section("## Arguments", "## Version History")
    rows = [
        [c.strip() for c in line.strip().strip("|").split("|")]
        for line in args.splitlines()
        if line.strip().startswith("|")
    ][2:]
    params = inspect.signature(KitchenEnv.__init__).parameters
    assert [r[0] for r in rows] == [p for p in params if p != "self"]
    for name, _, default, _ in rows:
        value = params[name].default
        assert default == ("SUBTASKS" if value == SUBTASKS else repr(value).replace("'", '"'))
    env.close()
