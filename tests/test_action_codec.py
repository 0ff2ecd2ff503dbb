"""Diffusion Policy's rotation_6d action representation: the maths, the codec, the wrapper policy,
the config switch and a tiny end-to-end run on an absolute-pose task registered here."""

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation
from tiny_training import synthetic_demonstrations, tiny_policy_config

from kan_policy.agents import cli
from kan_policy.agents.action_codec import (
    IdentityCodec,
    Rotation6DCodec,
    axis_angle_starts,
    codec_for_layout,
    codec_from_dict,
)
from kan_policy.agents.action_codec_policy import (
    ActionCodecPolicy,
    split_action_codec,
    with_action_codec,
)
from kan_policy.agents.chunked_policy import ChunkedPolicy
from kan_policy.agents.diffusion_policy import DiffusionPolicy
from kan_policy.agents.evaluation.records import load_records_json
from kan_policy.agents.policy_checkpoint import (
    load_policy_snapshot,
    read_snapshot_metadata,
    save_policy_snapshot,
)
from kan_policy.agents.rotations import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_rotation_6d,
    rotation_6d_to_matrix,
)
from kan_policy.agents.training.assembly import TrainingSettings, assemble_offline_training
from kan_policy.agents.training.config_schema import validate
from kan_policy.agents.training.hydra_entry import compose_config
from kan_policy.agents.training.run_setup import make_action_codec, run_identity
from kan_policy.envs import get_task
from kan_policy.envs.robomimic.env import ROTVEC_BOUND  # rad: the abs envs' rotation box
from kan_policy.envs.task_registry import (
    DemoSource,
    EpisodeOutcome,
    InfoField,
    LayoutField,
    PlotSpec,
    TaskSpec,
    register_task,
    unregister_task,
)

ONE_ARM = (
    LayoutField("eef_target_pos", 3, "m (world frame)"),
    LayoutField("eef_target_rot", 3, "rad (axis-angle, world frame)"),
    LayoutField("gripper", 1, "normalised (+1 closes)"),
)
TWO_ARMS = tuple(
    LayoutField(f"robot{arm}_{f.name}", f.dim, f.unit) for arm in (0, 1) for f in ONE_ARM
)


def _random_rotvecs(n, seed=0, max_norm=ROTVEC_BOUND):
    """Rotation vectors of any direction with norms 0 .. max_norm, plus the edge cases."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    norms = rng.uniform(0, max_norm, size=(n, 1))
    edges = [0.0, 1e-9, 1e-4, math.pi - 1e-6, math.pi, math.pi + 1e-6, math.pi + 1e-3]
    norms[: len(edges), 0] = edges
    return axis * norms


def _matrices(rotvecs):
    return Rotation.from_rotvec(np.asarray(rotvecs, dtype=np.float64)).as_matrix()


# ----------------------------------------------------------------------------- maths


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_rodrigues_and_the_log_map_agree_with_scipy(dtype):
    rotvecs = _random_rotvecs(500)
    tolerance = 2e-6 if dtype == torch.float32 else 1e-12
    matrices = axis_angle_to_matrix(torch.tensor(rotvecs, dtype=dtype))
    assert matrices.dtype == dtype
    np.testing.assert_allclose(matrices.numpy(), _matrices(rotvecs), atol=tolerance)
    logs = matrix_to_axis_angle(torch.tensor(_matrices(rotvecs), dtype=dtype))
    assert (torch.linalg.vector_norm(logs, dim=-1) <= math.pi + 1e-6).all()  # canonical
    np.testing.assert_allclose(_matrices(logs.numpy()), _matrices(rotvecs), atol=tolerance)


def test_six_d_is_the_first_two_rows_and_gram_schmidt_inverts_it():
    matrices = torch.tensor(_matrices(_random_rotvecs(100)))
    six_d = matrix_to_rotation_6d(matrices)
    torch.testing.assert_close(six_d[:, :3], matrices[:, 0])
    torch.testing.assert_close(six_d[:, 3:], matrices[:, 1])
    torch.testing.assert_close(rotation_6d_to_matrix(six_d), matrices)


def test_any_non_degenerate_six_d_vector_decodes_to_a_proper_rotation():
    generator = torch.Generator().manual_seed(0)
    six_d = 3 * torch.randn(1000, 6, generator=generator, dtype=torch.float64)
    matrices = rotation_6d_to_matrix(six_d)
    eye = torch.eye(3, dtype=torch.float64).expand(1000, 3, 3)
    torch.testing.assert_close(matrices @ matrices.transpose(-1, -2), eye)
    torch.testing.assert_close(torch.linalg.det(matrices), torch.ones(1000, dtype=torch.float64))
    # A perturbed (not orthonormal) 6-D vector decodes near the rotation it came from.
    clean = torch.tensor(_matrices(_random_rotvecs(1000)))
    noisy = matrix_to_rotation_6d(clean) * 1.3 + 0.01 * torch.randn(1000, 6, generator=generator)
    assert (rotation_6d_to_matrix(noisy) - clean).abs().max() < 0.05


def test_six_d_is_continuous_where_axis_angle_jumps():
    """A gripper pointing down turning about the vertical: its rotation vector has norm ~pi."""
    yaw = np.linspace(-0.5, 0.5, 201)
    tilt = np.linspace(-0.02, 0.02, 201)  # passes through exactly pi: the canonical vector flips
    path = Rotation.from_euler("z", yaw[:, None]) * Rotation.from_euler(
        "x", math.pi + tilt[:, None]
    )
    rotvecs = path.as_rotvec()
    rotvec_steps = np.linalg.norm(np.diff(rotvecs, axis=0), axis=1)
    assert rotvec_steps.max() > 5.0  # a flip of ~2 pi
    six_d = matrix_to_rotation_6d(torch.tensor(path.as_matrix()))
    six_d_steps = torch.linalg.vector_norm(six_d.diff(dim=0), dim=-1)
    assert six_d_steps.max() < 0.02  # 5 mrad of yaw and 0.2 mrad of tilt per step
    # ... and encoding the flipping vectors gives that continuous path too.
    encoded = Rotation6DCodec(3, (0,)).encode(torch.tensor(rotvecs))
    torch.testing.assert_close(encoded, six_d)


# ----------------------------------------------------------------------------- codec


@pytest.mark.parametrize("layout", [ONE_ARM, TWO_ARMS], ids=["one_arm", "two_arms"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_round_trip_gives_the_same_rotation_and_keeps_the_other_entries(layout, dtype):
    codec = codec_for_layout("rotation_6d", layout)
    arms = len(layout) // 3
    assert (codec.env_dim, codec.model_dim) == (7 * arms, 10 * arms)
    n = 300
    rng = np.random.default_rng(1)
    action = rng.uniform(-1, 1, size=(n, codec.env_dim))
    for arm in range(arms):
        action[:, 7 * arm + 3 : 7 * arm + 6] = _random_rotvecs(n, seed=arm)
    env_action = torch.tensor(action, dtype=dtype).reshape(3, 100, -1)  # batched (..., D)
    model_action = codec.encode(env_action)
    assert model_action.shape == (3, 100, codec.model_dim) and model_action.dtype == dtype
    decoded = codec.decode(model_action)
    assert decoded.shape == env_action.shape and decoded.dtype == dtype
    tolerance = 5e-6 if dtype == torch.float32 else 1e-12
    for arm in range(arms):
        pos, rot, grip = slice(7 * arm, 7 * arm + 3), slice(7 * arm + 3, 7 * arm + 6), 7 * arm + 6
        torch.testing.assert_close(decoded[..., pos], env_action[..., pos], rtol=0, atol=0)
        torch.testing.assert_close(decoded[..., grip], env_action[..., grip], rtol=0, atol=0)
        np.testing.assert_allclose(
            _matrices(decoded[..., rot].reshape(-1, 3).numpy()),
            _matrices(action[:, rot]),
            atol=tolerance,
        )
        # the canonical vector: inside the env's +-2 pi box
        assert (torch.linalg.vector_norm(decoded[..., rot], dim=-1) <= math.pi + 1e-5).all()
    # DP's layout: per arm [pos 3, rotation_6d 6, gripper 1]
    matrices = torch.tensor(_matrices(action[:, 3:6]), dtype=dtype)
    torch.testing.assert_close(
        model_action.reshape(n, -1)[:, 3:9], matrix_to_rotation_6d(matrices), atol=tolerance,
        rtol=0,
    )  # fmt: skip


def test_the_rotation_blocks_come_from_the_task_layout():
    assert axis_angle_starts(get_task("KP/CanAbs-v0").action) == (3,)
    assert axis_angle_starts(TWO_ARMS) == (3, 10)
    assert axis_angle_starts(get_task("KP/Can-v0").action) == ()  # delta: scaled, not a rotvec
    assert codec_for_layout("axis_angle", ONE_ARM) == IdentityCodec(7)
    with pytest.raises(ValueError, match=r"axis-angle.*target_pos \(2, px\); use axis_angle"):
        codec_for_layout("rotation_6d", get_task("KP/PushTKeypoints-v0").action)
    with pytest.raises(ValueError, match="must be one of"):
        codec_for_layout("quaternion", ONE_ARM)
    with pytest.raises(ValueError, match="4 entries, not 3"):
        axis_angle_starts((LayoutField("rot", 4, "rad (axis-angle)"),))


def test_codecs_round_trip_through_their_dicts():
    for codec in (IdentityCodec(2), Rotation6DCodec(14, (3, 10))):
        assert codec_from_dict(codec.to_dict()) == codec
    with pytest.raises(ValueError, match="unknown action codec"):
        codec_from_dict({"kind": "euler"})
    with pytest.raises(ValueError, match="non-overlapping"):
        Rotation6DCodec(7, (3, 5))


# ----------------------------------------------------------------------------- policy

ABS_OBS_DIM = 5


def _pose_demonstrations(n_episodes=4, length=30):
    """Synthetic rows whose 7-D actions turn a downward gripper through the pi flip."""
    rows = synthetic_demonstrations(n_episodes, length)
    position = rows["observation"][:, :2]
    n = rows.shape[0]
    yaw = torch.linspace(-1.0, 1.0, n, dtype=torch.float64).numpy()
    rotation = Rotation.from_euler("z", yaw[:, None]) * Rotation.from_euler("x", math.pi)
    action = torch.cat(
        [
            position,
            torch.zeros(n, 1),
            torch.tensor(rotation.as_rotvec(), dtype=torch.float32),
            torch.sign(position[:, :1]),
        ],
        dim=-1,
    )
    rows.set("action", action)
    return rows


def _tiny_6d_policy():
    config = replace(tiny_policy_config("dp_c"), action_dim=10, env_id="KP/LiftAbs-v0")
    return ActionCodecPolicy(DiffusionPolicy(config), Rotation6DCodec(7, (3,)))


@pytest.mark.usefixtures("eager_kan", "single_thread")
def test_a_tiny_run_trains_the_model_on_10_d_and_its_snapshot_emits_7_d(tmp_path):
    torch.manual_seed(0)
    rows = _pose_demonstrations()
    policy = _tiny_6d_policy()
    policy.fit_normalizer(rows["observation"], rows["action"])
    assert policy.normalizer.input_stats("action")["min"].shape == (10,)
    settings = TrainingSettings(
        steps=6, batch_size=8, lr=1e-3, warmup_steps=1, log_interval=1, progress_bar=False
    )
    run = assemble_offline_training(
        policy, rows, settings, seed=0, snapshot_dir=tmp_path / "snapshots"
    )
    run.trainer.train()

    path = tmp_path / "snapshots" / "last.ckpt"
    metadata = read_snapshot_metadata(path)
    assert metadata["policy_config"]["action_dim"] == 10
    assert metadata["action_codec"] == {"kind": "rotation_6d", "env_dim": 7, "rotation_starts": [3]}
    loaded, _ = load_policy_snapshot(path, expected_env_id="KP/LiftAbs-v0")
    assert isinstance(loaded, ActionCodecPolicy) and loaded.config.action_dim == 10
    assert isinstance(loaded, ChunkedPolicy)
    model, codec = split_action_codec(loaded)
    assert isinstance(model, DiffusionPolicy) and codec.env_dim == loaded.env_action_dim == 7
    obs = rows["observation"][:2].expand(3, 2, -1)
    loaded.set_sampling_seed(0)
    action_pred, action_chunk = loaded(obs)
    assert action_pred.shape == (3, 8, 7) and action_chunk.shape == (3, 4, 7)
    assert action_chunk[..., 3:6].abs().max() <= ROTVEC_BOUND
    run.ema.module.set_sampling_seed(0)
    torch.testing.assert_close(run.ema.module(obs)[1], action_chunk)


@pytest.mark.usefixtures("eager_kan", "single_thread")
@pytest.mark.parametrize("family", ["bet", "ibc"])
def test_bet_and_ibc_train_behind_the_codec_too(family):
    from test_bet import tiny_bet
    from test_ibc import tiny_ibc

    from kan_policy.agents.offline_training import make_optimizer
    from kan_policy.agents.window_sampler import make_window_buffer

    build = {"bet": tiny_bet, "ibc": tiny_ibc}[family]
    model = build()  # fitted on 2-D actions; refitted on the encoded ones below
    config = replace(model.config, action_dim=10)
    policy = with_action_codec(type(model)(config), Rotation6DCodec(7, (3,)))
    rows = _pose_demonstrations()
    rows.set("action", rows["action"] + 0.01 * torch.randn(rows["action"].shape))  # IBC: ranges
    policy.fit_normalizer(rows["observation"], rows["action"])
    buffer = make_window_buffer(
        rows, horizon=config.horizon, n_obs_steps=config.n_obs_steps,
        n_action_steps=config.n_action_steps, batch_size=8,
        generator=torch.Generator().manual_seed(0),
    )  # fmt: skip
    loss = policy.make_loss(generator=torch.Generator().manual_seed(1), mask_padding=True)
    optimizer = make_optimizer(policy, lr=1e-3, betas=(0.9, 0.95), weight_decay=0.0)
    batch = buffer.sample()
    total = sum(v for k, v in loss(batch).items() if k.startswith("loss_"))
    total.backward()
    optimizer.step()
    assert batch["action"].shape[-1] == 7  # the batch is left in env actions
    _, chunk = policy.eval()(rows["observation"][:2].expand(1, 2, -1))
    assert chunk.shape == (1, config.n_action_steps, 7) and chunk.isfinite().all()


def test_snapshots_without_a_codec_load_as_plain_policies(tmp_path, monkeypatch):
    import kan_policy.agents.policy_checkpoint as checkpoint

    rows = synthetic_demonstrations()
    policy = DiffusionPolicy(tiny_policy_config("dp_c"))
    policy.fit_normalizer(rows["observation"], rows["action"])
    assert with_action_codec(policy, IdentityCodec(2)) is policy
    path = save_policy_snapshot(policy, tmp_path / "plain.ckpt")
    metadata = read_snapshot_metadata(path)
    assert metadata["action_codec"] == {"kind": "identity", "env_dim": 2}
    assert type(load_policy_snapshot(path)[0]) is DiffusionPolicy
    del metadata["action_codec"]  # what a snapshot written before codecs holds
    monkeypatch.setattr(checkpoint, "read_snapshot_metadata", lambda _path: metadata)
    loaded, _ = checkpoint.load_policy_snapshot(path)
    assert type(loaded) is DiffusionPolicy
    assert split_action_codec(loaded) == (loaded, IdentityCodec(2))
    metadata["action_codec"] = Rotation6DCodec(7, (3,)).to_dict()  # 10-D model: not this one
    with pytest.raises(ValueError, match=r"plain\.ckpt: .*2-D actions.*10-D"):
        checkpoint.load_policy_snapshot(path)


# ----------------------------------------------------------------------------- config


def test_the_config_refuses_rotation_6d_for_push_t_with_a_clear_error():
    cfg = compose_config("dp_c", ["env=KP/PushTKeypoints-v0", "policy.action_rotation=rotation_6d"])
    with pytest.raises(
        ValueError,
        match=r"policy\.action_rotation=rotation_6d for KP/PushTKeypoints-v0: .*axis-angle",
    ):
        validate(cfg)
    with pytest.raises(ValueError, match=r"policy\.action_rotation=euler.*must be one of"):
        validate(compose_config("dp_c", ["policy.action_rotation=euler"]))


def test_rotation_6d_on_an_absolute_task_is_valid_and_enters_the_run_identity():
    cfg = compose_config("dp_c", ["env=KP/CanAbs-v0", "policy.action_rotation=rotation_6d"])
    validate(cfg)
    assert make_action_codec(cfg) == Rotation6DCodec(7, (3,))
    assert run_identity(cfg)["policy"]["action_rotation"] == "rotation_6d"
    default = compose_config("dp_c", ["env=KP/CanAbs-v0"])
    assert make_action_codec(default) == IdentityCodec(7)  # no default changed
    assert "action_rotation" not in run_identity(default)["policy"]  # older runs still resume


# ----------------------------------------------------------------------------- end to end

POSE_ENV_ID = "KPTest/PoseReach-v0"
POS_BOUND = 1.0  # m
REACH_RADIUS = 0.02  # m


class PoseReachEnv(gym.Env):
    """An end effector put at each absolute target pose (robomimic's abs action layout).

    Observation: ``{"eef_pos": (3,) m, "eef_quat": (4,), "goal": (4,) m, rad}`` (goal position
    and yaw); action: ``[pos 3 m, axis-angle 3 rad, gripper 1]`` in a box of ``+-2 pi`` for the
    rotation. A rotation outside the box is an error (so the policy's decoding is checked);
    positions and the gripper are clipped, as our envs do.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    observation_space = gym.spaces.Dict(
        {
            "eef_pos": gym.spaces.Box(-POS_BOUND, POS_BOUND, (3,), np.float64),
            "eef_quat": gym.spaces.Box(-1.0, 1.0, (4,), np.float64),
            "goal": gym.spaces.Box(-math.pi, math.pi, (4,), np.float64),
        }
    )
    action_space = gym.spaces.Box(
        np.array([-POS_BOUND] * 3 + [-ROTVEC_BOUND] * 3 + [-1.0], dtype=np.float32),
        np.array([POS_BOUND] * 3 + [ROTVEC_BOUND] * 3 + [1.0], dtype=np.float32),
    )

    def __init__(self, render_mode=None, render_size=32):
        self.render_mode, self.render_size = render_mode, render_size

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._pos = self.np_random.uniform(-0.5, 0.5, 3)
        self._rot = Rotation.from_euler("zx", [self.np_random.uniform(-1, 1), math.pi])
        self._goal = np.concatenate([self.np_random.uniform(-0.5, 0.5, 3), [1.5]])
        return self._observation(), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (7,) or np.abs(action[3:6]).max() > ROTVEC_BOUND:
            raise ValueError(f"not an action of the box's rotations: {action}")
        action = np.clip(action, self.action_space.low, self.action_space.high)
        self._pos, self._rot = action[:3], Rotation.from_rotvec(action[3:6])
        info = self._info()
        reached = bool(info["distance"] < REACH_RADIUS)
        return self._observation(), -float(info["distance"]), reached, False, info

    def render(self):
        return np.zeros((self.render_size, self.render_size, 3), dtype=np.uint8)

    def _observation(self):
        return {"eef_pos": self._pos.copy(), "eef_quat": self._rot.as_quat(), "goal": self._goal}

    def _info(self):
        distance = np.linalg.norm(self._goal[:3] - self._pos)
        return {"tcp_pos": self._pos.copy(), "distance": np.float64(distance)}


class PoseReachExpert:
    """Moves 10 cm per axis and turns 0.1 rad of yaw per step to the goal, gripper down."""

    VERSION = "1"

    def __init__(self, seed):
        del seed  # deterministic

    def reset(self, env):
        pass

    def act(self, obs, env):
        pos = obs["eef_pos"] + np.clip(obs["goal"][:3] - obs["eef_pos"], -0.1, 0.1)
        x_axis = Rotation.from_quat(obs["eef_quat"]).as_matrix()[:, 0]  # (cos yaw, sin yaw, 0)
        yaw = math.atan2(x_axis[1], x_axis[0])
        yaw += np.clip(obs["goal"][3] - yaw, -0.1, 0.1)
        rotvec = Rotation.from_euler("zx", [yaw, math.pi]).as_rotvec()
        return np.concatenate([pos, rotvec, [1.0]])


def _reach_outcome(info):
    closest = float(np.min(info["distance"]))
    return EpisodeOutcome(success=closest < REACH_RADIUS, score=float(np.clip(1 - closest, 0, 1)))


@pytest.fixture
def pose_task():
    register_task(
        TaskSpec(
            env_id=POSE_ENV_ID,
            entry_point=PoseReachEnv,
            family="posereach",
            dataset_name="posereach",
            control_dt=0.1,
            max_episode_steps=12,
            test_start_seed=7000,
            test_episodes=2,
            observation=(
                LayoutField("eef_pos", 3, "m"),
                LayoutField("eef_quat", 4, "quaternion (x, y, z, w)"),
                LayoutField("goal", 4, "m, rad"),
            ),
            action=ONE_ARM,
            info_fields=(
                InfoField("tcp_pos", (3,), "float64", "m"),
                InfoField("distance", (), "float64", "m"),
            ),
            state_keys=("tcp_pos",),
            outcome=_reach_outcome,
            end_effector_key="tcp_pos",
            length_unit="m",
            speed_epsilon=0.005,
            min_speed=0.01,
            demos=DemoSource(expert=PoseReachExpert),
            plot=PlotSpec(extent=(-1.0, 1.0, -1.0, 1.0)),
        )
    )
    yield get_task(POSE_ENV_ID)
    unregister_task(POSE_ENV_ID)


@pytest.mark.usefixtures("eager_kan", "single_thread")
def test_collect_train_with_rotation_6d_and_evaluate(pose_task, tmp_path):
    data, run, out = tmp_path / "data", tmp_path / "run", tmp_path / "eval"
    collect = ["collect", "--env", POSE_ENV_ID, "--episodes", "3", "--workers", "1"]
    assert cli.main([*collect, "--out", str(data)]) == 0
    assert cli.main([
        "train", "dp_c", f"env={POSE_ENV_ID}", "policy.action_rotation=rotation_6d",
        f"run_dir={run}", f"data.root={data}", "data.episodes=3", "data.generate=false",
        "threads=1", "policy.horizon=8", "policy.n_action_steps=4",
        "policy.num_inference_steps=2", "train.steps=2", "train.batch_size=4",
        "train.progress_bar=false", "logger.backend=", "optim.warmup_steps=1",
        "eval.num_envs=2", "eval.during_training_episodes=0", "model.preset=tiny",
    ]) == 0  # fmt: skip
    policy, metadata = load_policy_snapshot(run / "snapshots" / "last.ckpt")
    assert metadata["policy_config"]["action_dim"] == 10 == policy.config.action_dim
    assert policy.env_action_dim == 7
    # the env refuses actions outside its box: both evaluations stepped it with decoded ones
    assert (
        cli.main(["evaluate", str(run), "--out", str(out), "--threads", "1", "--no-progress"]) == 0
    )
    records = load_records_json(out / "results.json")
    assert [r.seed for r in records] == [7000, 7001]
    assert all(1 <= r.steps <= pose_task.max_episode_steps for r in records)
