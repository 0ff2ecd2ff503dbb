"""A second task plugs in without library changes: a 2-D point mass registered from this test.

It has its own env (a dict observation), scripted expert and success rule, and runs
collect -> tiny train -> evaluate -> report through the public functions the ``kan-policy``
command uses.
"""

import json

import gymnasium as gym
import numpy as np
import pytest

from kan_policy.agents import cli
from kan_policy.agents.evaluation.records import load_records_json
from kan_policy.envs import get_task
from kan_policy.envs.dataset_catalog import dataset_name
from kan_policy.envs.demo_dataset import read_dataset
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

ENV_ID = "KPTest/PointMass-v0"
REACH_RADIUS = 0.05  # m
MAX_STEP = 0.1  # m per control step


class PointMassEnv(gym.Env):
    """A point mass in the unit square moved by bounded displacements towards a drawn goal.

    Observation: ``{"position": (2,) m, "goal": (2,) m}``; action: displacement ``(2,)`` m,
    clipped to ``±0.1``; terminates when within 0.05 m of the goal.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    observation_space = gym.spaces.Dict(
        {
            "position": gym.spaces.Box(0.0, 1.0, (2,), np.float64),
            "goal": gym.spaces.Box(0.0, 1.0, (2,), np.float64),
        }
    )
    action_space = gym.spaces.Box(-MAX_STEP, MAX_STEP, (2,), np.float32)

    def __init__(self, render_mode=None, render_size=32, max_step=MAX_STEP):
        self.render_mode, self.render_size = render_mode, render_size
        self.max_step = max_step  # m per control step (a slower variant for DemoSource.env_kwargs)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._position = self.np_random.uniform(0.1, 0.9, 2)
        self._goal = self.np_random.uniform(0.1, 0.9, 2)
        return self._observation(), self._info()

    def step(self, action):
        step = np.clip(np.asarray(action, dtype=np.float64), -self.max_step, self.max_step)
        self._position = np.clip(self._position + step, 0.0, 1.0)
        info = self._info()
        reached = bool(info["distance"] < REACH_RADIUS)
        return self._observation(), -float(info["distance"]), reached, False, info

    def render(self):
        frame = np.zeros((self.render_size, self.render_size, 3), dtype=np.uint8)
        x, y = (self._position * (self.render_size - 1)).astype(int)
        frame[y, x] = 255
        return frame

    def _observation(self):
        return {"position": self._position.copy(), "goal": self._goal.copy()}

    def _info(self):
        return {
            "ee_position": self._position.copy(),
            "distance": np.float64(np.linalg.norm(self._goal - self._position)),
        }


class PointMassExpert:
    """Heads straight for the goal at the largest allowed step."""

    VERSION = "1"

    def __init__(self, seed):
        del seed  # deterministic

    def reset(self, env):
        pass

    def act(self, obs, env):
        return np.clip(obs["goal"] - obs["position"], -MAX_STEP, MAX_STEP)


def reach_outcome(info):
    closest = float(np.min(info["distance"]))
    return EpisodeOutcome(success=closest < REACH_RADIUS, score=float(np.clip(1 - closest, 0, 1)))


@pytest.fixture(scope="module")
def point_mass():
    register_task(
        TaskSpec(
            env_id=ENV_ID,
            entry_point=PointMassEnv,
            family="pointmass",
            dataset_name="pointmass",
            control_dt=0.1,
            max_episode_steps=20,
            test_start_seed=5000,
            test_episodes=2,
            observation=(LayoutField("position", 2, "m"), LayoutField("goal", 2, "m")),
            action=(LayoutField("displacement", 2, "m"),),
            info_fields=(
                InfoField("ee_position", (2,), "float64", "m"),
                InfoField("distance", (), "float64", "m"),
            ),
            state_keys=("ee_position",),
            outcome=reach_outcome,
            end_effector_key="ee_position",
            length_unit="m",
            speed_epsilon=0.002,
            min_speed=0.01,
            demos=DemoSource(expert=PointMassExpert),
            plot=PlotSpec(extent=(0.0, 1.0, 0.0, 1.0)),
        )
    )
    yield get_task(ENV_ID)
    unregister_task(ENV_ID)


@pytest.mark.usefixtures("eager_kan", "single_thread")
def test_collect_train_evaluate_report(point_mass, tmp_path):
    data, run, out = tmp_path / "data", tmp_path / "run", tmp_path / "eval"
    # COLLECT with the task's own expert (dict observations flattened in layout order).
    assert (
        cli.main(
            ["collect", "--env", ENV_ID, "--episodes", "3", "--workers", "1", "--out", str(data)]
        )
        == 0
    )
    rows, metadata = read_dataset(data / dataset_name(ENV_ID))
    assert [f["name"] for f in metadata["observation_layout"]] == ["position", "goal"]
    assert [c["key"] for c in metadata["info_columns"]] == ["ee_position", "distance"]
    assert rows["observation"].shape[-1] == 4 and rows["state"].shape[-1] == 2
    assert bool(rows["next", "terminated"][-1])  # the expert reaches the goal
    # TRAIN (tiny), evaluating on the task's test seeds with its episode cap by default.
    assert cli.main([
        "train", "kp_c", f"env={ENV_ID}", f"run_dir={run}", f"data.root={data}", "data.episodes=3",
        "data.generate=false", "threads=1", "policy.horizon=8", "policy.n_action_steps=4",
        "policy.num_inference_steps=2", "train.steps=2", "train.batch_size=4",
        "train.progress_bar=false", "logger.backend=", "optim.warmup_steps=1",
        "eval.num_envs=2", "eval.during_training_episodes=0", "model.preset=tiny",
    ]) == 0  # fmt: skip
    # EVALUATE and REPORT through the same command a user runs.
    assert (
        cli.main(["evaluate", str(run), "--out", str(out), "--threads", "1", "--no-progress"]) == 0
    )
    records = load_records_json(out / "results.json")
    assert [r.seed for r in records] == list(point_mass.test_seeds)
    assert {(r.task, r.length_unit, r.dt) for r in records} == {(ENV_ID, "m", 0.1)}
    assert all(r.steps <= point_mass.max_episode_steps for r in records)
    assert (out / "trajectories.png").stat().st_size > 0
    assert json.loads((out / "summary.json").read_text())[0]["episodes"] == 2


def test_demonstrations_are_collected_in_the_env_of_the_demo_source(point_mass, tmp_path):
    """``DemoSource.env_kwargs`` shape the collection env only; the collection's own win."""
    import dataclasses

    from kan_policy.envs.demo_collection import collect_demos

    slow = dataclasses.replace(
        point_mass,
        env_id="KPTest/PointMassSlow-v0",
        dataset_name="pointmass_slow",
        demos=dataclasses.replace(point_mass.demos, env_kwargs={"max_step": MAX_STEP / 4}),
    )
    register_task(slow)
    try:

        def largest_move(**kwargs):
            root = tmp_path / str(len(list(tmp_path.iterdir())))
            path = collect_demos(slow.env_id, 2, root=root, workers=1, progress=False, **kwargs)
            rows, _ = read_dataset(path)
            moves = rows["next", "ee_position"] - rows["state"]  # state: position before the step
            return moves.abs().max().item()

        assert largest_move() == pytest.approx(MAX_STEP / 4)
        assert largest_move(env_kwargs={"max_step": MAX_STEP}) == pytest.approx(MAX_STEP)
        assert gym.make(slow.env_id).unwrapped.max_step == MAX_STEP  # the evaluation's env
    finally:
        unregister_task(slow.env_id)


def test_a_dataset_of_another_task_is_refused(point_mass, tmp_path):
    cli.main(
        ["collect", "--env", ENV_ID, "--episodes", "1", "--workers", "1", "--out", str(tmp_path)]
    )
    (tmp_path / dataset_name(ENV_ID)).rename(tmp_path / dataset_name("KP/PushT-v0"))
    with pytest.raises(SystemExit):
        cli.main(["train", "kp_c", "env=KP/PushT-v0", f"data.root={tmp_path}", "data.episodes=1",
                  "data.generate=false", f"run_dir={tmp_path / 'run'}"])  # fmt: skip


def test_torchrl_env_flattens_a_dict_observation_in_layout_order(point_mass):
    # The layout lists "position" before "goal" (not sorted), as the datasets store it.
    from kan_policy.envs import make_env
    from kan_policy.envs.task_registry import flatten_observation

    gym_obs, _ = gym.make(ENV_ID).reset(seed=7)
    td = make_env(ENV_ID, seed=7).reset()
    np.testing.assert_allclose(
        td["observation"].numpy(), flatten_observation(point_mass, gym_obs), rtol=1e-6
    )
