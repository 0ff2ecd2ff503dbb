"""robomimic envs on robosuite: spec (docstring), API checks, determinism, bad input, experts."""

from __future__ import annotations

import inspect
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from scipy.spatial.transform import Rotation
from torchrl.envs.utils import check_env_specs

from kan_policy.envs import get_task, make_env
from kan_policy.envs.robomimic.env import (
    ROBOSUITE_OBJECT_KEY,
    RobomimicEnv,
    absolute_action_bounds,
    robosuite_kwargs,
)
from kan_policy.envs.robomimic.task import ABS_TASKS, ROBOT_REACH, TASKS
from kan_policy.envs.robomimic.waypoints import continuous_rotvec
from kan_policy.envs.task_registry import flatten_observation, resolve

ENV_IDS = [t.env_id for t in TASKS.values()]
#: Diffusion Policy's low-dim obs_dim, action_dim and max_steps per task.
DP_OBS_DIMS = {
    "KP/Lift-v0": 19,
    "KP/Can-v0": 23,
    "KP/Square-v0": 23,
    "KP/Transport-v0": 59,
    "KP/ToolHang-v0": 53,
}
DP_ACTION_DIMS = {"KP/Transport-v0": 14}  # else 7
DP_MAX_STEPS = {"KP/Transport-v0": 700, "KP/ToolHang-v0": 700}  # else 400
ONE_ARM_KEYS = ["robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"]
#: DP's transport_lowdim obs_keys (robot0's keys, then robot1's).
TWO_ARM_KEYS = [*ONE_ARM_KEYS, "robot1_eef_pos", "robot1_eef_quat", "robot1_gripper_qpos"]
NEW_IDS = ["KP/Transport-v0", "KP/ToolHang-v0"]
#: The absolute-action variants (one-arm tasks with an expert), the delta id of each.
ABS_IDS = {t.env_id: TASKS[name].env_id for name, t in ABS_TASKS.items()}


@pytest.fixture(scope="module")
def lift():
    env = gym.make("KP/Lift-v0")
    yield env
    env.close()


def _flat(env, obs):
    return flatten_observation(get_task(env.spec.id), obs)


def _rollout(env, actions, **reset_kwargs):
    obs, info = env.reset(**reset_kwargs)
    observations, states = [_flat(env, obs)], [info["sim_state"]]
    for action in actions:
        obs, _, _, _, info = env.step(action)
        observations.append(_flat(env, obs))
        states.append(info["sim_state"])
    return np.stack(observations), np.stack(states)


# --- the registry entries -------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_dims_and_key_order_are_diffusion_policys(env_id):
    task = get_task(env_id)
    assert task.obs_dim == DP_OBS_DIMS[env_id]
    assert task.action_dim == DP_ACTION_DIMS.get(env_id, 7)
    names = [f.name for f in task.observation]
    arm_keys = TWO_ARM_KEYS if env_id == "KP/Transport-v0" else ONE_ARM_KEYS
    assert names == ["object", *arm_keys]
    max_steps = DP_MAX_STEPS.get(env_id, 400)
    assert (task.max_episode_steps, task.control_dt, task.length_unit) == (max_steps, 0.05, "m")
    assert task.demos.expert is not None
    # Tool Hang: a scripted ph expert only (no mh one)
    assert (not task.demos.scripted) == (env_id == "KP/ToolHang-v0")


def test_importing_the_suite_does_not_import_robosuite():
    code = "import sys, kan_policy.envs; print('robosuite' in sys.modules, 'mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


# One id in the default run (the five share the class); all under -m slow (~3-10 s each).
@pytest.mark.parametrize(
    "env_id", [ENV_IDS[0], *(pytest.param(e, marks=pytest.mark.slow) for e in ENV_IDS[1:])]
)
def test_gymnasium_check_env(env_id):
    env = gym.make(env_id, disable_env_checker=True)
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


def test_torchrl_check_env_specs():
    env = make_env("KP/Can-v0", seed=0, n_obs_steps=2)
    try:
        check_env_specs(env)
        rollout = env.rollout(3)
        assert rollout["observation"].shape == (3, 23)
        assert rollout["next", "eef_pos"].shape == (3, 3)
    finally:
        env.close()


def test_torchrl_check_env_specs_two_arms():
    env = make_env("KP/Transport-v0", seed=0, n_obs_steps=2)
    try:
        check_env_specs(env)
        rollout = env.rollout(2)
        assert rollout["observation"].shape == (2, 59) and rollout["action"].shape == (2, 14)
        assert rollout["next", "eef_pos"].shape == (2, 2, 3)
    finally:
        env.close()


# --- the docstring is the spec --------------------------------------------------------------------
def _section(title: str, end: str) -> str:
    doc = RobomimicEnv.__doc__
    start = doc.index(title)
    return doc[start : doc.index(end, start)]


def _rows(section: str) -> list[list[str]]:
    lines = [line.strip() for line in section.splitlines() if line.strip().startswith("|")]
    return [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]


def test_observation_table_matches_spaces_and_layouts():
    # The table's columns against the layouts; the spaces against the layouts: the next test.
    rows = _rows(_section("## Observation Space", "## Rewards"))
    columns = ["Lift", "PickPlaceCan", "NutAssemblySquare", "TwoArmTransport", "ToolHang"]
    words = ("Lift", "Can", "Square", "Transport", "ToolHang")
    header = _section("## Observation Space", "| Key")
    for column, env_name in enumerate(columns, start=1):
        task = get_task(TASKS[env_name].env_id)
        present = [r for r in rows if r[column] != "-"]  # "-": the task has no such key
        assert [r[0] for r in present] == [f.name for f in task.observation]
        for row, field in zip(present, task.observation):
            assert int(row[column]) == field.dim == TASKS[env_name].key_dims[field.name]
            assert row[-1].split(",")[0] in field.unit
        assert sum(int(r[column]) for r in present) == DP_OBS_DIMS[task.env_id]
        assert f"{DP_OBS_DIMS[task.env_id]}-D for" in header
    info = _section("## Info", "## Starting State")
    for env_name, word in zip(columns, words):
        dim = TASKS[env_name].sim_state_dim
        assert f"{dim} {word}" in info
        assert get_task(TASKS[env_name].env_id).info_field("sim_state").shape == (dim,)
    assert "Transport (2, 3)" in info
    assert get_task("KP/Transport-v0").info_field("eef_pos").shape == (2, 3)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_the_spaces_match_the_layouts_and_the_measured_sizes(env_id):
    # object_dim and sim_state_dim are constants measured once; a fresh sim must give them.
    task = get_task(env_id)
    env = gym.make(env_id, disable_env_checker=True)
    try:
        space = env.observation_space
        assert list(space) == [f.name for f in task.observation]
        assert [space[f.name].shape for f in task.observation] == [
            (f.dim,) for f in task.observation
        ]
        assert env.action_space == gym.spaces.Box(-1.0, 1.0, (task.action_dim,), np.float32)
        obs, info = env.reset(seed=0)
        robosuite_env = env.unwrapped.robosuite_env
        raw = robosuite_env._get_observations(force_update=True)
        rm_task = env.unwrapped.task
        assert raw[ROBOSUITE_OBJECT_KEY].shape == (rm_task.object_dim,) == obs["object"].shape
        assert robosuite_env.sim.get_state().flatten().shape == (rm_task.sim_state_dim,)
        assert robosuite_env.action_dim == task.action_dim
        assert len(robosuite_env.robots) == rm_task.arms
        eef = np.stack([obs[f"robot{i}_eef_pos"] for i in range(rm_task.arms)])
        np.testing.assert_array_equal(info["eef_pos"], eef.reshape(info["eef_pos"].shape))
    finally:
        env.close()


def test_action_table_matches_the_space_and_layout():
    rows = _rows(_section("## Action Space", '`action_mode="absolute"`:'))
    sizes = []
    for row in rows:
        first, _, last = row[0].partition("-")
        sizes.append(int(last or first) - int(first) + 1)
        assert (float(row[2]), float(row[3])) == (-1.0, 1.0)
    layout = get_task("KP/Lift-v0").action
    assert sizes == [f.dim for f in layout] and sum(sizes) == 7
    assert "`Box(-1.0, 1.0, (7,), float32)`" in RobomimicEnv.__doc__


def _abs_tables() -> tuple[list[list[str]], list[list[str]]]:
    section = _section('`action_mode="absolute"`:', "## Observation Space")
    entries, boxes = section.split("| Task")
    return _rows(entries), _rows("| Task" + boxes)


def test_absolute_action_tables_match_the_layout_and_the_bounds():
    entries, boxes = _abs_tables()
    sizes = []
    for row in entries:
        first, _, last = row[0].partition("-")
        sizes.append(int(last or first) - int(first) + 1)
    layout = get_task("KP/LiftAbs-v0").action
    assert sizes == [f.dim for f in layout] and sum(sizes) == 7
    assert [r[-1].split(" ")[0] for r in entries] == ["m", "rad", "+1"]
    assert [f.unit.split(" ")[0] for f in layout] == ["m", "rad", "normalised"]
    assert (entries[1][2], entries[1][3]) == ("-2 pi", "2 pi")
    assert f"`R` = {ROBOT_REACH} m" in RobomimicEnv.__doc__
    # each row's box is its formula of b and t (the sim's values: the next test)
    assert [r[0] for r in boxes] == ["Lift", "Can", "Square"]
    for row in boxes:
        b = np.array([float(v) for v in row[1].strip("()").split(",")])
        t = float(row[2])
        (x0, x1), (y0, y1), (z0, z1) = ([float(v) for v in c.split(",")] for c in row[3:6])
        expected = [b[0], b[0] + ROBOT_REACH, b[1] - ROBOT_REACH, b[1] + ROBOT_REACH, t]
        np.testing.assert_allclose([x0, x1, y0, y1, z0, z1], [*expected, b[2] + ROBOT_REACH])


@pytest.mark.parametrize(
    "env_id",
    [
        "KP/LiftAbs-v0",
        *(pytest.param(e, marks=pytest.mark.slow) for e in ["KP/CanAbs-v0", "KP/SquareAbs-v0"]),
    ],
)
def test_absolute_action_space_is_the_documented_box(env_id, request):
    _, boxes = _abs_tables()
    word = env_id.removeprefix("KP/").removesuffix("Abs-v0")
    (row,) = [r for r in boxes if r[0] == word]
    own = env_id != "KP/LiftAbs-v0"  # Lift: the module's env
    env = gym.make(env_id, disable_env_checker=True) if own else request.getfixturevalue("lift_abs")
    try:
        rs = env.unwrapped.robosuite_env
        b = [float(v) for v in row[1].strip("()").split(",")]
        np.testing.assert_allclose(rs.robots[0].base_pos, b)
        assert float(rs.model.mujoco_arena.table_top_abs[2]) == pytest.approx(float(row[2]))
        low, high = absolute_action_bounds(rs)
        space = env.action_space
        assert space == gym.spaces.Box(low.astype(np.float32), high.astype(np.float32))
        boxed = [[float(v) for v in c.split(",")] for c in row[3:6]]
        np.testing.assert_allclose(np.stack([low[:3], high[:3]], 1), boxed, atol=1e-3)
        np.testing.assert_allclose(high[3:], [2 * np.pi] * 3 + [1.0])
        np.testing.assert_allclose(low[3:], [-2 * np.pi] * 3 + [-1.0])
    finally:
        if own:
            env.close()


def test_arguments_table_matches_the_signature():
    rows = _rows(_section("## Arguments", "## Version History"))
    params = inspect.signature(RobomimicEnv.__init__).parameters
    documented = {r[0]: r[2] for r in rows}
    assert set(documented) == set(params) - {"self"}
    for name, default in documented.items():
        assert default == repr(params[name].default).replace("'", '"')


def test_spaces_are_the_documented_ones(lift):
    assert lift.action_space == gym.spaces.Box(-1.0, 1.0, (7,), np.float32)
    assert all(b.dtype == np.float64 for b in lift.observation_space.values())
    assert lift.spec.max_episode_steps == 400


# --- determinism and state restore ----------------------------------------------------------------
def test_same_seed_same_trajectory_whatever_ran_before(lift):
    actions = np.random.default_rng(0).uniform(-1, 1, (15, 7))
    first = _rollout(lift, actions, seed=7)
    _rollout(lift, actions[:5], seed=8)
    again = _rollout(lift, actions, seed=7)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    other = _rollout(lift, actions[:1], seed=8)
    assert not np.array_equal(other[0][0], first[0][0])


def test_a_new_env_gives_the_same_trajectory_whatever_the_global_rng(lift):
    # robosuite draws Lift's cube size when the env is made: another process must see it too.
    actions = np.random.default_rng(2).uniform(-1, 1, (5, 7))
    np.random.seed(987)
    other = gym.make("KP/Lift-v0")
    try:
        for a, b in zip(_rollout(lift, actions, seed=3), _rollout(other, actions, seed=3)):
            np.testing.assert_array_equal(a, b)
    finally:
        other.close()


def test_reset_leaves_the_global_numpy_rng_alone(lift):
    np.random.seed(123)
    expected = np.random.random()
    np.random.seed(123)
    lift.reset(seed=5)
    lift.reset()
    assert np.random.random() == expected


@pytest.mark.parametrize("env_id", ["KP/Can-v0", *NEW_IDS])
def test_a_recorded_initial_state_replays_exactly(env_id):
    env = gym.make(env_id)
    try:
        actions = np.random.default_rng(1).uniform(-1, 1, (15, *env.action_space.shape))
        observations, states = _rollout(env, actions, seed=11)
        _rollout(env, actions[:3], seed=12)
        replayed = _rollout(env, actions, options={"state": states[0]})
        np.testing.assert_array_equal(replayed[0], observations)
        np.testing.assert_array_equal(replayed[1], states)
    finally:
        env.close()


# --- bad input ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("action", "message"),
    [(np.zeros(6), r"shape \(7,\)"), (np.full(7, np.nan), "finite"), ("left", "numeric")],
)
def test_bad_actions_are_refused(lift, action, message):
    lift.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        lift.step(action)


def test_huge_actions_are_clipped_to_the_box(lift):
    huge = np.array([1e308, -1e308, 5.0, -7.0, 1e9, -1e9, 3.0])
    clipped = _rollout(lift, [huge] * 3, seed=2)
    boxed = _rollout(lift, [np.clip(huge, -1, 1)] * 3, seed=2)
    np.testing.assert_array_equal(clipped[0], boxed[0])


@pytest.mark.parametrize(
    ("options", "message"),
    [({"state": np.zeros(5)}, r"options\['state'\] must have shape \(32,\)"), ({"x": 1}, "'x'")],
)
def test_bad_reset_options_are_refused(lift, options, message):
    with pytest.raises(ValueError, match=message):
        lift.reset(options=options)


def test_bad_constructor_arguments_are_refused():
    with pytest.raises(ValueError, match="PickPlaceCan"):
        RobomimicEnv(env_name="Stack")
    with pytest.raises(ValueError, match="render_mode"):
        RobomimicEnv(render_mode="human")
    with pytest.raises(ValueError, match=r"action_mode must be one of \['delta', 'absolute'\]"):
        RobomimicEnv(action_mode="relative")
    with pytest.raises(ValueError, match=r"NutAssemblySquare.*with action_mode='absolute'"):
        RobomimicEnv(env_name="ToolHang", action_mode="absolute")


def test_transport_takes_arm_0s_action_then_arm_1s():
    env = gym.make("KP/Transport-v0")
    try:
        obs, info = env.reset(seed=0)
        start = info["eef_pos"]
        # Arm 0: +x of its base frame, which faces across the table (world +y); arm 1 holds.
        action = np.zeros(14)
        action[0] = 1.0
        for _ in range(5):
            obs, _, _, _, info = env.step(action)
        moved = info["eef_pos"] - start
        assert moved[0, 1] > 0.02 and abs(moved[0, 0]) < 0.01
        assert np.linalg.norm(moved[1]) < 0.005
        np.testing.assert_array_equal(info["eef_pos"][1], obs["robot1_eef_pos"])
    finally:
        env.close()


def test_terminate_on_success_ends_the_episode_only_when_set(monkeypatch):
    # The Tool Hang expert needs ~450 steps to succeed; robosuite's check is forced instead.
    for terminate in (True, False):
        env = gym.make("KP/ToolHang-v0", terminate_on_success=terminate)
        try:
            env.reset(seed=0)
            rs = env.unwrapped.robosuite_env
            monkeypatch.setattr(rs, "_check_success", lambda: True)
            _, _, terminated, truncated, info = env.step(np.zeros(7))
            assert info["is_success"] and terminated is terminate and not truncated
            if terminate:
                with pytest.raises(ResetNeeded):
                    env.step(np.zeros(7))
        finally:
            env.close()


def test_step_before_reset_and_after_termination_raise():
    env = RobomimicEnv()
    try:
        with pytest.raises(ResetNeeded):
            env.step(np.zeros(7))
    finally:
        env.close()


# --- rendering ------------------------------------------------------------------------------------
# Transport's offscreen renderer takes ~5 s to start: under -m slow (the code path is shared).
@pytest.mark.parametrize(
    "env_id",
    ["KP/Lift-v0", "KP/ToolHang-v0", pytest.param("KP/Transport-v0", marks=pytest.mark.slow)],
)
def test_rgb_array_render_shows_the_scene(env_id):
    env = gym.make(env_id, render_mode="rgb_array", render_size=48)
    try:
        env.reset(seed=0)
        frame = env.render()
        assert frame.shape == (48, 48, 3) and frame.dtype == np.uint8 and frame.std() > 5
    finally:
        env.close()


# --- the scripted experts -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "env_id",
    [
        "KP/Lift-v0",
        pytest.param("KP/Can-v0", marks=pytest.mark.slow),  # Can: ~15 s
        pytest.param("KP/Square-v0", marks=pytest.mark.slow),  # Square: ~5 s
        "KP/LiftAbs-v0",
        pytest.param("KP/CanAbs-v0", marks=pytest.mark.slow),
        pytest.param("KP/SquareAbs-v0", marks=pytest.mark.slow),
    ],
)
def test_expert_solves_one_episode_and_is_deterministic(env_id):
    env = gym.make(env_id)
    expert = resolve(get_task(env_id).demos.expert)
    try:
        runs = []
        for _ in range(2):
            obs, _ = env.reset(seed=3)
            policy = expert(3)
            policy.reset(env)
            actions, terminated, truncated = [], False, False
            while not (terminated or truncated):
                actions.append(policy.act(obs, env))
                obs, _, terminated, truncated, info = env.step(actions[-1])
            runs.append(np.stack(actions))
        assert terminated and info["is_success"]
        np.testing.assert_array_equal(runs[0], runs[1])
        assert all(a in env.action_space for a in runs[0])
        if env_id in ABS_IDS:
            # target poses, continuous: no axis-angle jump between steps
            assert np.abs(np.diff(runs[0][:, 3:6], axis=0)).max() < 0.5
        else:
            assert np.abs(runs[0]).max() <= 1.0
    finally:
        env.close()


@pytest.mark.slow  # two Square episodes: ~10 s
def test_absolute_expert_moves_the_arm_as_the_delta_expert():
    # The absolute action is the goal pose of the delta action: the same episode in both modes.
    paths = []
    for env_id in ("KP/Square-v0", "KP/SquareAbs-v0"):
        env = gym.make(env_id)
        try:
            obs, info = env.reset(seed=3)
            policy = resolve(get_task(env_id).demos.expert)(3)
            policy.reset(env)
            positions, terminated, truncated = [info["eef_pos"]], False, False
            while not (terminated or truncated):
                obs, _, terminated, truncated, info = env.step(policy.act(obs, env))
                positions.append(info["eef_pos"])
            paths.append(np.stack(positions))
        finally:
            env.close()
    # float32 rounding of the poses (~1e-7 m) may end a tolerance wait a step apart: compare
    # each position with the other path's within 2 steps (seed 3: at most 5.9 mm, while lowering)
    delta_path, abs_path = paths
    assert abs(len(delta_path) - len(abs_path)) <= 3
    gaps = [
        np.linalg.norm(abs_path[max(i - 2, 0) : i + 3] - p, axis=-1).min()
        for i, p in enumerate(delta_path[: len(abs_path)])
    ]
    assert max(gaps) < 1e-2


def test_square_expert_grasps_the_handle_and_puts_the_nut_on_the_peg():
    from kan_policy.envs.robomimic.expert import SquareExpert, _handle_grasp_point

    assert get_task("KP/Square-v0").demos.expert.endswith(":SquareExpert")
    env = gym.make("KP/Square-v0")
    try:
        obs, _ = env.reset(seed=3)
        rs = env.unwrapped.robosuite_env
        nut, data = rs.nuts[rs.nut_id], rs.sim.data
        # the grasp lies on the handle's axis, beyond its centre (clear of the ring)
        grasp = _handle_grasp_point(rs, nut)
        handle = data.site_xpos[rs.sim.model.site_name2id(nut.important_sites["handle"])]
        handle_distance = np.linalg.norm(handle - data.body_xpos[rs.obj_body_id[nut.name]])
        assert handle_distance < np.linalg.norm(grasp) < handle_distance + 0.02
        assert abs(grasp[1]) < 1e-9 and abs(grasp[2]) < 1e-9
        policy = SquareExpert(3)
        policy.reset(env)
        phases, terminated, truncated, peak = [], False, False, 0.0
        while not (terminated or truncated):
            action = policy.act(obs, env)
            assert np.abs(action).max() <= 1.0
            if not phases or phases[-1] != policy._tracker.phase.name:
                phases.append(policy._tracker.phase.name)
            obs, _, terminated, truncated, info = env.step(action)
            peak = max(peak, data.body_xpos[rs.obj_body_id[nut.name]][2])
        assert terminated and info["is_success"]
        assert phases[:6] == ["approach", "descend", "grasp", "lift", "carry", "enter"]
        # carried above the peg's top (a fact the sim gives: body centre + box half-height)
        peg = rs.peg1_body_id
        peg_geom = np.flatnonzero(rs.sim.model.geom_bodyid == peg)[0]
        assert peak > data.body_xpos[peg][2] + rs.sim.model.geom_size[peg_geom][2]
    finally:
        env.close()


# --- absolute actions -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def lift_abs():
    env = gym.make("KP/LiftAbs-v0")
    yield env
    env.close()


def _grip_site_pose(env):
    rs = env.unwrapped.robosuite_env
    site = rs.robots[0].eef_site_id["right"]
    data = rs.sim.data
    return np.array(data.site_xpos[site]), Rotation.from_matrix(data.site_xmat[site].reshape(3, 3))


@pytest.mark.parametrize(("abs_id", "delta_id"), list(ABS_IDS.items()))
def test_absolute_entries_share_the_tasks_layout_and_name_their_own_data(abs_id, delta_id):
    task, delta = get_task(abs_id), get_task(delta_id)
    assert abs_id == delta_id.replace("-v0", "Abs-v0")
    assert task.dataset_name == f"{delta.dataset_name}_abs"
    assert task.observation == delta.observation and task.info_fields == delta.info_fields
    assert task.max_episode_steps == delta.max_episode_steps
    assert task.kwargs == {**delta.kwargs, "action_mode": "absolute"}
    assert delta.kwargs["action_mode"] == "delta"
    assert task.demos.expert == delta.demos.expert
    assert [f.name for f in task.action] == ["eef_target_pos", "eef_target_rot", "gripper"]
    assert task.action[-1] == delta.action[-1] and task.action_dim == 7


def test_absolute_input_is_robosuites_world_frame_absolute_osc():
    arm = robosuite_kwargs("Lift", action_mode="absolute")["controller_configs"]["body_parts"]
    assert (arm["right"]["input_type"], arm["right"]["input_ref_frame"]) == ("absolute", "world")
    delta = robosuite_kwargs("Lift")["controller_configs"]["body_parts"]["right"]
    assert (delta["input_type"], delta["input_ref_frame"]) == ("delta", "base")


def test_the_current_pose_as_action_holds_the_arm_and_a_target_is_reached_in_world(lift_abs):
    obs, _ = lift_abs.reset(seed=0)
    position, rotation = _grip_site_pose(lift_abs)
    np.testing.assert_array_equal(position, obs["robot0_eef_pos"])
    hold = np.concatenate([position, rotation.as_rotvec(), [-1.0]])
    for _ in range(10):
        obs, *_ = lift_abs.step(hold)
    now, turned = _grip_site_pose(lift_abs)
    # measured: < 1 um and < 1e-4 deg over 10 steps (robosuite 1.5.1, MuJoCo 3.3)
    assert np.linalg.norm(now - position) < 5e-4
    assert np.degrees((turned * rotation.inv()).magnitude()) < 0.1
    # A world-frame target 5 cm off, turned 0.3 rad about world z, written as the other of its
    # two axis-angle vectors: reached within 1.5 mm / 0.15 deg in 30 steps (a base-frame reading
    # would aim ~1 m away).
    target = position + np.array([0.05, -0.04, -0.03])
    goal = Rotation.from_euler("z", 0.3) * rotation
    rotvec = goal.as_rotvec()
    other = rotvec * (1.0 - 2.0 * np.pi / np.linalg.norm(rotvec))
    for _ in range(30):
        obs, *_ = lift_abs.step(np.concatenate([target, other, [-1.0]]))
    now, turned = _grip_site_pose(lift_abs)
    assert np.linalg.norm(now - target) < 3e-3
    assert np.degrees((turned * goal.inv()).magnitude()) < 0.5


@pytest.mark.parametrize(
    ("action", "message"),
    [(np.zeros(6), r"shape \(7,\)"), (np.full(7, np.nan), "finite"), ("left", "numeric")],
)
def test_bad_absolute_actions_are_refused(lift_abs, action, message):
    lift_abs.reset(seed=0)
    bad = np.array([0.0, 0.0, 1.0, 0.0, np.inf, 0.0, 1.0]) if message == "finite" else action
    for value in (action, bad):
        with pytest.raises(ValueError, match=message):
            lift_abs.step(value)


def test_absolute_actions_are_clipped_to_the_box(lift_abs):
    huge = np.array([1e308, -1e308, -5.0, 70.0, -1e9, 9.0, 3.0])
    space = lift_abs.action_space
    clipped = _rollout(lift_abs, [huge] * 3, seed=2)
    boxed = _rollout(lift_abs, [np.clip(huge, space.low, space.high)] * 3, seed=2)
    np.testing.assert_array_equal(clipped[0], boxed[0])


def test_continuous_rotvec_picks_the_vector_nearest_the_previous():
    down = Rotation.from_rotvec([np.pi - 0.01, 0.0, 0.0])
    past = Rotation.from_rotvec([-(np.pi - 0.02), 0.0, 0.0])  # angle pi - 0.02 about -x
    np.testing.assert_allclose(continuous_rotvec(down, None), down.as_rotvec())
    chosen = continuous_rotvec(down, past.as_rotvec())
    np.testing.assert_allclose(chosen, [-(np.pi + 0.01), 0.0, 0.0])
    assert (Rotation.from_rotvec(chosen) * down.inv()).magnitude() < 1e-9
