"""robomimic's task facts and their registry entries (no simulator import: numpy only).

The env (`kan_policy.envs.robomimic.env`), the experts and the HDF5 files read these
constants; the rest of the code reads the :class:`~kan_policy.envs.task_registry.TaskSpec`
entries. Facts measured on robosuite 1.5.1 with the Panda arm (``shared/docs/environments.md``
§2.2): observation keys and sizes, and the size of the flattened MuJoCo state
``[time, qpos, qvel]`` of each task's model.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from kan_policy.envs.task_registry import (
    DemoSource,
    EpisodeOutcome,
    InfoField,
    LayoutField,
    PlotSpec,
    TaskSpec,
    register_task,
)

ROBOT = "Panda"
CONTROL_FREQ = 20  # Hz: robomimic's datasets and Diffusion Policy's evaluation
MAX_EPISODE_STEPS = 400  # Diffusion Policy's max_steps for Lift, Can and Square
#: Test reset seeds 100000..100049 (Diffusion Policy's robomimic test seeds start at 100000).
TEST_START_SEED, TEST_EPISODES = 100000, 50
#: robomimic's low-dim observation keys in Diffusion Policy's order (``obs_keys``).
OBJECT_KEY = "object"
ROBOT_KEYS = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")
OBS_KEYS = (OBJECT_KEY, *ROBOT_KEYS)
ACTION_DIM = 7  # OSC_POSE delta: dx dy dz [m], axis-angle [rad], gripper


@dataclass(frozen=True)
class RobomimicTask:
    """One robomimic task: its robosuite env and the sizes its model gives.

    Attributes:
        env_id: Gymnasium id.
        env_name: robosuite env name (``robosuite.make(env_name, ...)``; robomimic's
            ``env_args["env_name"]``).
        dataset_name: Base name of its datasets.
        object_dim: Size of robomimic's ``object`` observation (robosuite ``object-state``).
        sim_state_dim: Size of the flattened MuJoCo state ``[time, qpos, qvel]``.
    """

    env_id: str
    env_name: str
    dataset_name: str
    object_dim: int
    sim_state_dim: int

    @property
    def obs_dim(self) -> int:
        """Size of the flat observation (DP's ``obs_dim``)."""
        return self.object_dim + 3 + 4 + 2


LIFT = RobomimicTask("KP/Lift-v0", "Lift", "lift", object_dim=10, sim_state_dim=32)
CAN = RobomimicTask("KP/Can-v0", "PickPlaceCan", "can", object_dim=14, sim_state_dim=71)
SQUARE = RobomimicTask(
    "KP/Square-v0", "NutAssemblySquare", "square", object_dim=14, sim_state_dim=45
)
#: robosuite env name -> task.
TASKS: dict[str, RobomimicTask] = {t.env_name: t for t in (LIFT, CAN, SQUARE)}


def robomimic_outcome(info: Mapping[str, np.ndarray]) -> EpisodeOutcome:
    """Outcome of an episode: success if robosuite's success check held after any step."""
    success = bool(np.asarray(info["is_success"], dtype=bool).any())
    return EpisodeOutcome(success=success, score=float(success))


#: Diffusion Policy's low-dim robomimic runs execute 8 of 16 actions; robomimic's ph datasets hold
#: 200 demonstrations per task.
TRAINING_DEFAULTS = {"policy.n_action_steps": 8, "data.episodes": 200}


def _spec(task: RobomimicTask, expert: str | None) -> TaskSpec:
    return TaskSpec(
        env_id=task.env_id,
        entry_point="kan_policy.envs.robomimic.env:RobomimicEnv",
        kwargs={"env_name": task.env_name},
        family="robomimic",
        dataset_name=task.dataset_name,
        control_dt=1.0 / CONTROL_FREQ,
        max_episode_steps=MAX_EPISODE_STEPS,
        test_start_seed=TEST_START_SEED,
        test_episodes=TEST_EPISODES,
        observation=(
            LayoutField(OBJECT_KEY, task.object_dim, "m, quaternion"),
            LayoutField("robot0_eef_pos", 3, "m"),
            LayoutField("robot0_eef_quat", 4, "quaternion (x, y, z, w)"),
            LayoutField("robot0_gripper_qpos", 2, "m"),
        ),
        action=(
            LayoutField("eef_delta_pos", 3, "normalised (1 = 0.05 m)"),
            LayoutField("eef_delta_rot", 3, "normalised (1 = 0.5 rad)"),
            LayoutField("gripper", 1, "normalised (+1 closes)"),
        ),
        info_fields=(
            InfoField("is_success", (), "bool"),
            InfoField("eef_pos", (3,), "float64", "m"),
            InfoField("sim_state", (task.sim_state_dim,), "float64", "s, qpos, qvel"),
        ),
        state_keys=("sim_state",),
        demo_info_keys=("is_success", "eef_pos"),
        outcome=robomimic_outcome,
        end_effector_key="eef_pos",
        length_unit="m",
        # v_eps 5 mm/s; the gate 1 cm/s drops the arm's resting samples.
        speed_epsilon=0.005,
        min_speed=0.01,
        demos=DemoSource(
            expert=expert,
            importers={
                "robomimic": "Import a robomimic HDF5 file (low-dim obs) with kan_policy.envs."
                "robomimic.hdf5_io.import_robomimic_hdf5(path, root=...)."
            },
            exporters={"robomimic-hdf5": "kan_policy.envs.robomimic.hdf5_io:export_robomimic_hdf5"},
        ),
        plot=PlotSpec(),
        training_defaults=TRAINING_DEFAULTS,
    )


LIFT_TASK = register_task(_spec(LIFT, "kan_policy.envs.robomimic.expert:LiftExpert"))
CAN_TASK = register_task(_spec(CAN, "kan_policy.envs.robomimic.expert:CanExpert"))
SQUARE_TASK = register_task(_spec(SQUARE, "kan_policy.envs.robomimic.expert:SquareExpert"))
