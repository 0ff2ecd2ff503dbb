"""Tests of the Push-T Gymnasium env against Diffusion Policy's (DP) numbers and Gymnasium's API."""

import math
import pickle
import re
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pymunk
import pytest
import shapely
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env, data_equivalence

import kan_policy.envs  # noqa: F401  (registers the ids)
from kan_policy.envs.pusht import env as pusht
from kan_policy.envs.pusht.env import PushTEnv

ENV_IDS = ["KP/PushT-v0", "KP/PushTKeypoints-v0"]
# DP's numbers (diffusion_policy/env/pusht/pusht_env.py), written out here independently of the env.
DP_BAR = [(-60, 30), (60, 30), (60, 0), (-60, 0)]
DP_STEM = [(-15, 30), (-15, 120), (15, 120), (15, 30)]
DP_GOAL = (256.0, 256.0, math.pi / 4)
DP_COG = (0.0, 45.0)
ALLOWED_CHECK_WARNINGS = ("recommend using a symmetric and normalized space",)


def dp_legacy_draw(seed):
    rs = np.random.RandomState(seed)
    return [
        rs.randint(50, 450),
        rs.randint(50, 450),
        rs.randint(100, 400),
        rs.randint(100, 400),
        rs.randn() * 2 * np.pi - np.pi,
    ]


def rotate(points, angle):
    c, s = math.cos(angle), math.sin(angle)
    return [(c * x - s * y, s * x + c * y) for x, y in points]


def world_polygons(x, y, angle):
    return [
        shapely.Polygon([(x + px, y + py) for px, py in rotate(shape, angle)])
        for shape in (DP_BAR, DP_STEM)
    ]


def dp_coverage(block_pose):
    """Coverage as the sum of pairwise box intersections (the T boxes only share an edge)."""
    block = world_polygons(*block_pose)
    goal = world_polygons(*DP_GOAL)
    inter = sum(b.intersection(g).area for b in block for g in goal)
    return inter / sum(g.area for g in goal)


@pytest.fixture
def env():
    e = PushTEnv()
    yield e
    e.close()


# --- Gymnasium API -------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_check_env_passes(env_id):
    e = gym.make(env_id, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(e.unwrapped)
    unexpected = [
        str(w.message)
        for w in caught
        if not any(allowed in str(w.message) for allowed in ALLOWED_CHECK_WARNINGS)
    ]
    assert unexpected == []


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_rollouts_are_identical(env_id):
    env_1, env_2 = gym.make(env_id), gym.make(env_id)
    out_1, out_2 = env_1.reset(seed=7), env_2.reset(seed=7)
    assert data_equivalence(out_1, out_2, exact=True)
    env_1.action_space.seed(3)
    for _ in range(50):
        action = env_1.action_space.sample()
        step_1, step_2 = env_1.step(action), env_2.step(action)
        assert data_equivalence(step_1, step_2, exact=True)
        if step_1[2] or step_1[3]:
            break


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pickle_round_trip_keeps_config_and_dynamics(env_id):
    env = gym.make(env_id, render_size=64).unwrapped
    clone = pickle.loads(pickle.dumps(env))
    assert (clone.obs_type, clone.render_size) == (env.obs_type, 64)
    out, out_clone = env.reset(seed=11), clone.reset(seed=11)
    assert data_equivalence(out, out_clone, exact=True)
    action = np.array([300.0, 200.0], dtype=np.float32)
    assert data_equivalence(env.step(action), clone.step(action), exact=True)


def test_make_via_module_prefix_in_fresh_interpreter_and_lazy_imports():
    code = (
        "import sys, gymnasium as gym\n"
        "import kan_policy.envs\n"
        "heavy = [m for m in ('robosuite', 'mujoco', 'torchrl', 'pymunk') if m in sys.modules]\n"
        "assert heavy == [], heavy\n"
        "env = gym.make('kan_policy.envs:KP/PushT-v0')\n"
        "assert env.spec.max_episode_steps == 300\n"
        "obs, _ = env.reset(seed=0)\n"
        "assert obs.shape == (5,)\n"
        "assert 'robosuite' not in sys.modules and 'mujoco' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_registered_specs():
    for env_id, dim in zip(ENV_IDS, (5, 20)):
        spec = gym.spec(env_id)
        assert spec.entry_point == "kan_policy.envs.pusht.env:PushTEnv"
        assert spec.max_episode_steps == 300
        assert gym.make(env_id).observation_space.shape == (dim,)


# --- physics constants ---------------------------------------------------------------------------
def test_physics_constants_match_dp(env):
    assert (pusht.SIM_HZ, pusht.CONTROL_HZ, pusht.N_SUBSTEPS) == (100, 10, 10)
    assert (pusht.K_P, pusht.K_V) == (100, 20)
    assert pusht.WORKSPACE_SIZE == 512
    assert env.metadata["render_fps"] == 10
    env.reset(seed=0)
    space = env._space
    assert space.damping == 0.0
    assert tuple(space.gravity) == (0.0, 0.0)
    assert space.iterations == 10  # pymunk default, DP does not set it

    agent = env._agent
    assert agent.body_type == pymunk.Body.KINEMATIC
    (circle,) = agent.shapes
    assert isinstance(circle, pymunk.Circle) and circle.radius == 15

    block = env._block
    assert block.mass == 1
    # DP counts the bar's moment twice: 2 * m (w^2 + h^2)/12 + m d^2 about the bar's (0, 0) edge.
    bar_moment = (120**2 + 30**2) / 12 + 15**2
    assert block.moment == pytest.approx(2 * bar_moment)
    assert tuple(block.center_of_gravity) == pytest.approx(DP_COG)
    polys = sorted(block.shapes, key=lambda s: s.area, reverse=True)
    assert [round(p.area) for p in polys] == [3600, 2700]
    assert sorted(map(tuple, polys[0].get_vertices())) == sorted(map(tuple, map(tuple, DP_BAR)))
    assert sorted(map(tuple, polys[1].get_vertices())) == sorted(map(tuple, map(tuple, DP_STEM)))
    for shape in space.shapes:
        assert shape.friction == 0.0  # DP sets friction on bodies, which pymunk ignores

    walls = [s for s in space.shapes if isinstance(s, pymunk.Segment)]
    expected = {
        ((5, 506), (5, 5)),
        ((5, 5), (506, 5)),
        ((506, 5), (506, 506)),
        ((5, 506), (506, 506)),
    }
    assert {(tuple(w.a), tuple(w.b)) for w in walls} == expected
    assert all(w.radius == 2 for w in walls)
    np.testing.assert_array_equal(pusht.GOAL_POSE, DP_GOAL)
    assert pusht.SUCCESS_THRESHOLD == 0.95


def test_pd_controller_matches_dp_update_rule(env):
    env.reset(options={"reset_to_state": [100.0, 100.0, 400.0, 400.0, 0.0]})
    target = np.array([130.0, 90.0])
    pos, vel = np.array([100.0, 100.0]), np.zeros(2)
    for _ in range(10):
        acc = 100 * (target - pos) + 20 * (0 - vel)
        vel = vel + acc * 0.01
        pos = pos + vel * 0.01
    obs, *_ = env.step(target)
    np.testing.assert_allclose(obs[:2], pos, rtol=0, atol=1e-9)
    np.testing.assert_allclose(env.get_state()[2:4], vel, rtol=0, atol=1e-9)


def test_zero_damping_block_keeps_no_velocity_after_push(env):
    env.reset(options={"reset_to_state": [256.0, 440.0, 256.0, 300.0, 0.0]})
    for _ in range(5):  # push the stem end upwards
        env.step(np.array([256.0, 380.0]))
    for _ in range(3):  # retreat until the contact is gone
        env.step(np.array([256.0, 480.0]))
    moved = env._block_pose()
    assert moved[1] < 299.0  # it was pushed
    for _ in range(3):  # with pymunk's default damping (1.0) the frictionless block would glide on
        info = env.step(np.array([256.0, 480.0]))[4]
        assert info["n_contacts"] == 0
    np.testing.assert_array_equal(env._block_pose(), moved)


def test_out_of_box_target_is_clipped_to_the_action_space():
    clipped, raw = PushTEnv(), PushTEnv()
    for e in (clipped, raw):
        e.reset(options={"reset_to_state": [480.0, 256.0, 150.0, 150.0, 0.0]})
    for _ in range(20):
        expected, *_ = clipped.step(np.array([512.0, 256.0]))
        obs, *_ = raw.step(np.array([700.0, 256.0]))
    np.testing.assert_array_equal(obs, expected)
    assert obs[0] <= 512  # the agent stays on the table (DP's would follow 700 through the wall)


# --- reset ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [100000, 100001, 0])
def test_reset_seed_equals_dp_legacy_draw(seed):
    ax, ay, bx, by, angle = dp_legacy_draw(seed)
    for legacy in (True, False):
        env = PushTEnv(legacy=legacy)
        obs, info = env.reset(seed=seed)
        assert info["n_contacts"] == 0  # the settling step moves nothing for these seeds
        if legacy:
            # position first, then angle: pymunk rotates about the centre of gravity
            cog_world = np.array([bx, by]) + np.array(DP_COG)
            origin = cog_world - np.array(rotate([DP_COG], angle)[0])
        else:
            origin = np.array([bx, by], dtype=float)
        np.testing.assert_allclose(obs[:2], [ax, ay], atol=1e-9)
        np.testing.assert_allclose(obs[2:4], origin, atol=1e-9)
        assert obs[4] == pytest.approx(angle % (2 * np.pi), abs=1e-9)
        np.testing.assert_allclose(info["block_pose"], [*origin, angle], atol=1e-9)


def test_unseeded_reset_draws_legacy_seed_from_np_random():
    env = PushTEnv()
    env.reset(seed=5)
    obs_unseeded, _ = env.reset()
    legacy_seed = int(np.random.default_rng(5).integers(0, 25536))
    obs_expected, _ = PushTEnv().reset(seed=legacy_seed)
    np.testing.assert_array_equal(obs_unseeded, obs_expected)


def test_reset_to_state_sets_exact_state():
    env = PushTEnv(legacy=False)
    obs, _ = env.reset(options={"reset_to_state": [100.0, 120.0, 300.0, 310.0, 7.0]})
    np.testing.assert_allclose(obs, [100, 120, 300, 310, 7.0 % (2 * np.pi)], atol=1e-9)
    with pytest.raises(ValueError, match="reset_to_state"):
        env.reset(options={"reset_to_state": [1.0, 2.0, 3.0]})
    with pytest.raises(ValueError, match="unknown keys"):
        env.reset(options={"reset_to": [1.0] * 5})


# --- coverage, reward, termination ---------------------------------------------------------------
@pytest.mark.parametrize(
    "state",
    [
        [50.0, 50.0, 256.0, 256.0, math.pi / 4],
        [50.0, 50.0, 270.0, 250.0, math.pi / 4 + 0.2],
        [50.0, 50.0, 300.0, 280.0, -1.0],
        [50.0, 50.0, 400.0, 100.0, 2.5],
    ],
)
def test_coverage_matches_independent_polygons(state):
    env = PushTEnv(legacy=False)
    _, info = env.reset(options={"reset_to_state": state})
    expected = dp_coverage(info["block_pose"])
    assert info["coverage"] == pytest.approx(expected, abs=1e-9)
    _, reward, terminated, truncated, info = env.step(np.array([50.0, 50.0]))
    expected = dp_coverage(info["block_pose"])
    assert info["coverage"] == pytest.approx(expected, abs=1e-9)
    assert reward == pytest.approx(min(expected / 0.95, 1.0))
    assert terminated == (expected > 0.95) and truncated is False
    assert isinstance(info["is_success"], np.bool_) and bool(info["is_success"]) == terminated


def test_coverage_matches_monte_carlo_estimate():
    pose = np.array([262.0, 250.0, math.pi / 4 + 0.15])
    rng = np.random.default_rng(0)
    goal = shapely.union_all(world_polygons(*DP_GOAL))
    block = shapely.union_all(world_polygons(*pose))
    min_x, min_y, max_x, max_y = goal.bounds
    pts = rng.uniform([min_x, min_y], [max_x, max_y], size=(200_000, 2))
    in_goal = shapely.contains_xy(goal, pts[:, 0], pts[:, 1])
    in_both = in_goal & shapely.contains_xy(block, pts[:, 0], pts[:, 1])
    estimate = in_both.sum() / in_goal.sum()
    assert pusht.block_goal_coverage(pose) == pytest.approx(estimate, abs=0.01)


def test_terminates_at_goal_and_refuses_further_steps():
    env = PushTEnv(legacy=False)
    env.reset(options={"reset_to_state": [60.0, 60.0, *DP_GOAL]})
    _, reward, terminated, _, info = env.step(np.array([60.0, 60.0]))
    assert terminated and reward == 1.0 and info["coverage"] == pytest.approx(1.0)
    with pytest.raises(ResetNeeded, match="terminated"):
        env.step(np.array([60.0, 60.0]))
    env.reset(seed=0)
    env.step(np.array([60.0, 60.0]))  # a reset clears it


def test_info_values_are_numpy_with_dtypes(env):
    _, info = env.reset(seed=3)
    _, _, _, _, info = env.step(np.array([250.0, 250.0]))
    assert set(info) == {"coverage", "is_success", "agent_pos", "block_pose", "n_contacts"}
    assert info["coverage"].dtype == np.float64 and info["is_success"].dtype == np.bool_
    assert info["agent_pos"].shape == (2,) and info["block_pose"].shape == (3,)
    assert info["n_contacts"].dtype == np.int64


def test_contacts_are_counted_as_dp_when_pushing(env):
    env.reset(options={"reset_to_state": [256.0, 440.0, 256.0, 300.0, 0.0]})
    points = []
    env._space.on_collision(  # DP's counter, replacing ours for this episode
        0, 0, post_solve=lambda arb, space, data: points.append(len(arb.contact_point_set.points))
    )
    reference = PushTEnv()
    reference.reset(options={"reset_to_state": [256.0, 440.0, 256.0, 300.0, 0.0]})
    for _ in range(5):
        points.clear()
        env.step(np.array([256.0, 380.0]))
        info = reference.step(np.array([256.0, 380.0]))[4]
        assert info["n_contacts"] == math.ceil(sum(points) / 10)
    assert info["n_contacts"] > 0
    env.reset(options={"reset_to_state": [60.0, 60.0, 300.0, 300.0, 0.0]})
    assert int(env.step(np.array([70.0, 60.0]))[4]["n_contacts"]) == 0


# --- bad input -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "action",
    [[np.nan, 1.0], [np.inf, 1.0], [1.0, 2.0, 3.0], [[1.0, 2.0]], [1.0], "ab", None],
)
def test_bad_actions_raise(env, action):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)


def test_step_before_reset_raises():
    with pytest.raises(ResetNeeded):
        PushTEnv().step(np.array([1.0, 1.0]))
    with pytest.raises(ResetNeeded):
        gym.make("KP/PushT-v0").step(np.array([1.0, 1.0], dtype=np.float32))


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"obs_type": "pixels"}, ValueError),
        ({"render_mode": "human"}, ValueError),
        ({"render_size": 0}, ValueError),
        ({"damping": -1.0}, ValueError),
        ({"legacy": 1}, TypeError),
    ],
)
def test_bad_constructor_arguments_raise(kwargs, error):
    with pytest.raises(error, match=next(iter(kwargs))):
        PushTEnv(**kwargs)


# --- simulator state for planning ----------------------------------------------------------------
def test_set_state_restores_body_state_and_close_future_in_contact(env):
    env.reset(options={"reset_to_state": [256.0, 440.0, 256.0, 300.0, 0.0]})
    for _ in range(3):
        env.step(np.array([256.0, 380.0]))  # pushing: a contact is active at the snapshot
    snapshot = env.get_state()
    assert snapshot.shape == (10,) and snapshot.dtype == np.float64
    actions = [np.array([256.0 + 3 * i, 380.0 - 4 * i]) for i in range(10)]
    future = np.array([env.step(a)[0] for a in actions])
    env.set_state(snapshot)
    np.testing.assert_array_equal(env.get_state(), snapshot)
    replay = np.array([env.step(a)[0] for a in actions])
    # pymunk's contact warm-start cache is not part of the state: close, not bit-exact
    np.testing.assert_allclose(replay, future, rtol=0, atol=1.0)


def test_set_state_is_bit_exact_from_a_contact_free_snapshot(env):
    env.reset(options={"reset_to_state": [100.0, 100.0, 300.0, 300.0, 0.3]})
    env.step(np.array([150.0, 120.0]))  # moving agent, far from the block
    snapshot = env.get_state()
    assert np.any(snapshot[2:4] != 0)
    actions = [np.array([300.0, 250.0])] * 12  # runs into the block
    future = [env.step(a) for a in actions]
    env.set_state(snapshot)
    replay = [env.step(a) for a in actions]
    assert data_equivalence(future, replay, exact=True)


def test_set_state_rejects_bad_input_and_clears_termination():
    env = PushTEnv(legacy=False)
    env.reset(options={"reset_to_state": [60.0, 60.0, *DP_GOAL]})
    snapshot = env.get_state()
    assert env.step(np.array([60.0, 60.0]))[2]
    env.set_state(snapshot)
    env.step(np.array([60.0, 60.0]))  # allowed again
    with pytest.raises(ValueError, match="state"):
        env.set_state(np.zeros(5))


def test_simulate_runs_the_same_physics_as_step_without_termination():
    stepped, simulated = PushTEnv(), PushTEnv()
    start = {"reset_to_state": [256.0, 440.0, 256.0, 300.0, 0.0]}
    stepped.reset(options=start)
    simulated.reset(options=start)
    actions = [np.array([256.0 + 2 * i, 380.0 - 3 * i]) for i in range(12)]  # pushing
    for action in actions:
        info = stepped.step(action)[-1]
        pose = simulated.simulate(action)
        np.testing.assert_array_equal(pose, info["block_pose"])
    np.testing.assert_array_equal(simulated.get_state(), stepped.get_state())
    with pytest.raises(ValueError, match="finite"):
        simulated.simulate(np.array([np.nan, 1.0]))
    with pytest.raises(ResetNeeded):
        PushTEnv().simulate(np.zeros(2))


# --- observations --------------------------------------------------------------------------------
def test_keypoints_are_nine_spread_points_inside_the_t():
    kps = pusht.TEE_KEYPOINTS
    assert kps.shape == (9, 2)
    tee = shapely.union_all([shapely.Polygon(DP_BAR), shapely.Polygon(DP_STEM)])
    assert all(tee.contains(shapely.Point(p)) for p in kps)
    dists = np.linalg.norm(kps[:, None] - kps[None], axis=-1) + np.eye(9) * 1e9
    assert dists.min() > 20.0  # spread out, not clustered
    # covers both parts and both bar ends
    assert (kps[:, 1] > 30).sum() >= 2 and (kps[:, 0] > 40).any() and (kps[:, 0] < -40).any()
    again = pusht.farthest_point_keypoints([np.array(DP_BAR), np.array(DP_STEM)], 9)
    np.testing.assert_array_equal(again, kps)


def test_keypoint_observation_is_transformed_keypoints():
    env = PushTEnv(obs_type="keypoints")
    obs, info = env.reset(seed=100000)
    x, y, angle = info["block_pose"]
    expected = np.array([(x + px, y + py) for px, py in rotate(pusht.TEE_KEYPOINTS, angle)])
    np.testing.assert_allclose(obs[:18].reshape(9, 2), expected, atol=1e-9)
    np.testing.assert_array_equal(obs[18:], info["agent_pos"])
    assert obs.dtype == env.observation_space.dtype


@pytest.mark.parametrize("obs_type", ["state", "keypoints"])
@pytest.mark.parametrize("legacy", [True, False])
def test_every_reset_draw_lies_in_the_observation_space(obs_type, legacy):
    # An unseeded reset (as check_env does) may draw any legacy seed in [0, 25536).
    env = PushTEnv(obs_type=obs_type, legacy=legacy)
    workspace = gym.spaces.Box(0.0, 512.0, env.observation_space.shape, np.float64)
    outside_workspace = 0
    for seed in range(0, 25536, 7):
        obs, _ = env.reset(seed=seed)
        assert obs in env.observation_space, (seed, obs)
        outside_workspace += obs not in workspace
    # Keypoints of a T drawn across a wall do leave [0, 512]: the widened bounds are needed.
    assert (outside_workspace > 0) == (obs_type == "keypoints")


# --- rendering -----------------------------------------------------------------------------------
@pytest.mark.parametrize("size", [96, 512])
def test_render_shows_goal_block_and_agent(size):
    from kan_policy.envs.pusht.rendering import AGENT_RGB, BLOCK_RGB, GOAL_RGB

    env = PushTEnv(render_mode="rgb_array", render_size=size, legacy=False)
    env.reset(options={"reset_to_state": [100.0, 400.0, 380.0, 120.0, 0.0]})
    image = env.render()
    assert image.shape == (size, size, 3) and image.dtype == np.uint8

    def pixel(x, y):
        return tuple(image[int(y * size / 512), int(x * size / 512)])

    goal_centre = np.array(DP_GOAL[:2]) + rotate([(0.0, 60.0)], DP_GOAL[2])[0]
    assert pixel(*goal_centre) == GOAL_RGB
    assert pixel(380.0, 120.0 + 75.0) == BLOCK_RGB  # middle of the stem
    assert pixel(100.0, 400.0) == AGENT_RGB


def test_render_without_mode_returns_none(env):
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode=None"):
        assert env.render() is None


# --- docstring is the spec -----------------------------------------------------------------------
def _table_rows(section):
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.strip().startswith("|") and re.fullmatch(r"\d+(-\d+)?", cells[0]):
            rows.append(cells)
    return rows


def _parse_bound(text):
    return float(text.replace("2π", str(2 * np.pi)))


def _section(doc, title, end):
    start = doc.index(title)
    return doc[start : doc.index(end, start)]


def _check_table(rows, space):
    lows, highs, count = [], [], 0
    for num, _, low, high, unit in rows:
        first, _, last = num.partition("-")
        n = int(last or first) - int(first) + 1
        assert int(first) == count, "table rows must be contiguous"
        count += n
        lows += [_parse_bound(low)] * n
        highs += [_parse_bound(high)] * n
        assert re.search(r"\((px|rad)\)", unit), unit
    assert (count,) == space.shape
    np.testing.assert_allclose(lows, space.low)
    np.testing.assert_allclose(highs, space.high)


def test_docstring_tables_match_spaces():
    doc = PushTEnv.__doc__
    action = _section(doc, "## Action Space", "## Observation Space")
    observation = _section(doc, "## Observation Space", "## Rewards")
    state_part, keypoint_part = observation.split('`obs_type="keypoints"`')

    for text, space in (
        (action, PushTEnv().action_space),
        (state_part, PushTEnv(obs_type="state").observation_space),
        (keypoint_part, PushTEnv(obs_type="keypoints").observation_space),
    ):
        _check_table(_table_rows(text), space)
        match = re.search(r"`Box\(([^`]*), \((\d+),\), (\w+)\)`", text)
        assert match, text
        assert (int(match.group(2)),) == space.shape
        assert np.dtype(match.group(3)) == space.dtype
    for section in ("Description", "Rewards", "Success Criteria", "Starting State"):
        assert f"## {section}" in doc
    for section in ("Episode End", "Arguments", "Version History"):
        assert f"## {section}" in doc


def test_docstring_arguments_table_matches_signature():
    import inspect

    args = _section(PushTEnv.__doc__, "## Arguments", "## Version History")
    rows = [
        [c.strip() for c in line.strip().strip("|").split("|")]
        for line in args.splitlines()
        if line.strip().startswith("|")
    ][2:]
    params = inspect.signature(PushTEnv.__init__).parameters
    documented = {r[0]: r[2] for r in rows}
    assert set(documented) == set(params) - {"self"}
    for name, default in documented.items():
        assert default == repr(params[name].default).replace("'", '"')
