"""The RM65-6F model: MuJoCo's kinematics equal the official MDH table; limits and IK hold."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import kan_policy.envs  # noqa: F401  (registers the ids)
from kan_policy.envs.rm65.arm_env import HOME_TCP, TOOL_DOWN, WORKSPACE_HIGH
from kan_policy.envs.rm65.kinematics import (
    JOINT_EFFORT_LIMITS,
    JOINT_LIMITS,
    JOINT_SPEED_LIMITS,
    LINK_MASSES,
    MDH,
    REACH,
    flange_pose,
    link_frames,
)
from kan_policy.envs.rm65.mjcf import TCP_OFFSET, scene_xml

# Both sides compute the same products of exact transforms: agreement is at float precision.
FK_TOLERANCE = 1e-9  # m and rotation-matrix entries
ENV_ID = "KP/RM65PushCup-v0"
SEEDS = 3  # random-action episodes (12 passed when written)


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_string(scene_xml())


def _random_configurations(n, seed=0):
    return np.random.default_rng(seed).uniform(-JOINT_LIMITS, JOINT_LIMITS, (n, 6))


def test_mjcf_flange_and_link_frames_equal_the_mdh_table(model):
    data = mujoco.MjData(model)
    flange = model.site("flange").id
    for q in _random_configurations(200):
        data.qpos[:6] = q
        mujoco.mj_kinematics(model, data)
        expected = flange_pose(q)
        np.testing.assert_allclose(data.site_xpos[flange], expected[:3, 3], atol=FK_TOLERANCE)
        np.testing.assert_allclose(
            data.site_xmat[flange].reshape(3, 3), expected[:3, :3], atol=FK_TOLERANCE
        )
        for i, frame in enumerate(link_frames(q)):
            body = model.body(f"link{i + 1}").id
            np.testing.assert_allclose(data.xpos[body], frame[:3, 3], atol=FK_TOLERANCE)


def test_tcp_is_the_flange_moved_along_its_z_axis(model):
    data = mujoco.MjData(model)
    for q in _random_configurations(20, seed=1):
        data.qpos[:6] = q
        mujoco.mj_kinematics(model, data)
        pose = flange_pose(q)
        np.testing.assert_allclose(
            data.site_xpos[model.site("tcp").id], pose[:3, 3] + TCP_OFFSET * pose[:3, 2], atol=1e-9
        )


def test_official_geometry_zero_pose_height_and_reach():
    # Zero angles point the arm straight up: 240.5 + 256 + 210 + 172.5 mm.
    np.testing.assert_allclose(flange_pose(np.zeros(6))[:3, 3], [0, 0, 0.879], atol=1e-12)
    shoulder = np.array([0.0, 0.0, MDH[0, 2]])
    distances = [
        np.linalg.norm(flange_pose(q)[:3, 3] - shoulder) for q in _random_configurations(2000)
    ]
    assert max(distances) <= REACH + 1e-12
    stretched = np.array([0.3, -1.2, 0.0, 0.7, 0.0, 0.4])  # elbow and wrist straight
    assert np.linalg.norm(flange_pose(stretched)[:3, 3] - shoulder) == pytest.approx(0.6385)


def test_model_holds_the_official_ranges_efforts_and_masses(model):
    for i in range(6):
        joint = model.joint(f"joint{i + 1}")
        np.testing.assert_allclose(joint.range, [-JOINT_LIMITS[i], JOINT_LIMITS[i]])
        np.testing.assert_allclose(
            model.actuator(f"servo{i + 1}").forcerange,
            [-JOINT_EFFORT_LIMITS[i], JOINT_EFFORT_LIMITS[i]],
        )
        assert model.body(f"link{i + 1}").mass[0] == pytest.approx(LINK_MASSES[i])
    np.testing.assert_allclose(np.rad2deg(JOINT_LIMITS), [178, 130, 135, 178, 128, 360])
    np.testing.assert_allclose(np.rad2deg(JOINT_SPEED_LIMITS), [180, 180, 225, 225, 225, 225])


def _arm_touches_something(arm):
    """Whether a geom of the arm or gripper (contype 2) is in contact."""
    contacts = arm.data.contact[: arm.data.ncon]
    return any(2 in arm.model.geom_contype[[c.geom1, c.geom2]] for c in contacts)


@pytest.mark.parametrize("seed", range(SEEDS))
def test_random_and_huge_actions_keep_joint_ranges_and_speed_limits(seed):
    env = gym.make(ENV_ID, max_episode_steps=None)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    arm = env.unwrapped
    rng = np.random.default_rng(seed)
    command = arm._command.copy()
    for step in range(100):
        scale = 1e6 if step % 3 == 0 else 1.0
        _, _, terminated, _, info = env.step(scale * env.action_space.sample())
        assert np.all(np.isfinite(arm.data.qpos))
        # The joint command respects the official ranges and speed limits exactly.
        assert np.all(np.abs(arm._command) <= JOINT_LIMITS)
        step_taken = np.abs(arm._command - command)
        assert np.all(step_taken <= JOINT_SPEED_LIMITS * arm.control_dt + 1e-12)
        # The servo follows the ramped command (contacts, e.g. the arm striking the cup, can
        # push it further: the limits are soft constraints there).
        if not _arm_touches_something(arm):
            assert np.all(np.abs(arm.data.qpos[:6]) <= JOINT_LIMITS + 0.01), arm.data.qpos[:6]
            speeds = np.abs(arm.data.qvel[:6])
            assert np.all(speeds <= 1.1 * JOINT_SPEED_LIMITS), arm.data.qvel[:6]
        if scale > 1:
            assert info["action_clipped"]
        command = arm._command.copy()
        if terminated:
            env.reset(seed=int(rng.integers(1000)))
            command = arm._command.copy()


def test_home_pose_and_small_moves_are_tracked():
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs["tcp_pos"], HOME_TCP, atol=2e-3)
    _, rotation = env.unwrapped.tcp_pose()
    np.testing.assert_allclose(rotation, TOOL_DOWN, atol=1e-3)
    delta = np.array([0.01, -0.01, -0.01, 0.0, 0.0, 0.0, 0.0], dtype=np.float32)
    for _ in range(5):
        env.step(delta)
    goal = HOME_TCP + 5 * delta[:3]
    np.testing.assert_allclose(env.unwrapped.commanded_tcp_pose()[0], goal, atol=1e-3)
    for _ in range(3):  # the servo lags the command by a few mm while moving
        obs, *_ = env.step(np.zeros(7, dtype=np.float32))
    np.testing.assert_allclose(obs["tcp_pos"], goal, atol=1e-3)


def test_unreachable_targets_leave_the_arm_at_a_finite_pose_inside_the_limits():
    env = gym.make(ENV_ID, max_episode_steps=None)
    env.reset(seed=0)
    arm = env.unwrapped
    outward = np.array([0.03, 0.03, 0.03, 0.2, -0.2, 0.2], dtype=np.float32)
    for _ in range(60):
        obs, *_ = env.step(np.append(outward, 0.0))
    assert np.all(np.isfinite(obs["joint_pos"])) and obs in env.observation_space
    assert np.all(np.abs(arm._command) <= JOINT_LIMITS)
    assert np.all(arm.commanded_tcp_pose()[0] <= WORKSPACE_HIGH + 1e-9)


# RealMan's URDF joint frames as MuJoCo converts them (../shared/docs/environments.md §1.4:
# body pos, quat w x y z, every joint a hinge about its body's z). An independent transcription
# of the same arm: its flange must coincide with the MDH table's at any joint angles.
URDF_BODIES = (
    ((0, 0, 0.2405), (1, 0, 0, 0)),
    ((0, 0, 0), (0.5, 0.5, -0.5, 0.5)),
    ((0.256, 0, 0), (0.7071, 0, 0, 0.7071)),
    ((0, -0.21, 0), (0.7071, 0.7071, 0, 0)),
    ((0, 0, 0), (0.7071, -0.7071, 0, 0)),
    ((0, -0.1725, 0), (0.7071, 0.7071, 0, 0)),
)
URDF_TOLERANCE = 1e-9  # m: normalising the 4-digit quaternions (0.7071) makes them exact


def _urdf_flange_position(q):
    pose = np.eye(4)
    for (pos, quat), angle in zip(URDF_BODIES, q):
        step = np.eye(4)
        matrix = np.empty(9)
        mujoco.mju_quat2Mat(matrix, np.asarray(quat, dtype=np.float64) / np.linalg.norm(quat))
        step[:3, :3], step[:3, 3] = matrix.reshape(3, 3), pos
        turn = np.eye(4)
        turn[:2, :2] = [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
        pose = pose @ step @ turn
    return pose[:3, 3]


def test_mdh_table_agrees_with_realmans_urdf_frames():
    for q in _random_configurations(200, seed=2):
        np.testing.assert_allclose(
            flange_pose(q)[:3, 3], _urdf_flange_position(q), atol=URDF_TOLERANCE
        )
