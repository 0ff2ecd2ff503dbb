"""robomimic's task facts and their registry entries (no simulator import: numpy only).

The env (`kan_policy.envs.robomimic.env`), the experts and the HDF5 files read these
constants; the rest of the code reads the :class:`~kan_policy.envs.task_registry.TaskSpec`
entries. Facts measured on robosuite 1.5.1 with Panda arms (``shared/docs/environments.md``
§2.2; ``tests/test_robomimic_env.py`` checks them against a freshly made env): observation
keys and sizes, and the size of the flattened MuJoCo state ``[time, qpos, qvel]`` of each
task's model. Transport has two arms (``robot0``, ``robot1``); the others have one.

Each task takes one of two action modes (:data:`ACTION_MODES`): ``"delta"`` (robomimic's
OSC_POSE delta actions; ``KP/<Task>-v0``) and ``"absolute"`` (the absolute target pose of the
end effector, as robomimic's/Diffusion Policy's ``abs`` datasets; ``KP/<Task>Abs-v0``, dataset
``<task>_abs``, for the one-arm tasks with a scripted expert: :data:`ABS_TASKS`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from kan_policy.envs.task_registry import (
    EXPERT_SOURCE,
    DemoSource,
    EpisodeOutcome,
    InfoField,
    LayoutField,
    PlotSpec,
    TaskSpec,
    register_task,
)

ROBOT = "Panda"
#: m: the Panda's maximum reach (Franka Emika's datasheet: 855 mm), the absolute-action box's size.
ROBOT_REACH = 0.855
CONTROL_FREQ = 20  # Hz: robomimic's datasets and Diffusion Policy's evaluation
MAX_EPISODE_STEPS = 400  # Diffusion Policy's max_steps for Lift, Can and Square
LONG_MAX_EPISODE_STEPS = 700  # Diffusion Policy's max_steps for Transport and Tool Hang
#: Test reset seeds 100000..100049 (Diffusion Policy's robomimic test seeds start at 100000).
TEST_START_SEED, TEST_EPISODES = 100000, 50
#: robomimic's low-dim observation keys in Diffusion Policy's order (``obs_keys``): ``object``,
#: then these per-arm entries (size, unit) of ``robot0``, then of ``robot1`` (Transport).
OBJECT_KEY = "object"
ARM_KEYS = {
    "eef_pos": (3, "m"),
    "eef_quat": (4, "quaternion (x, y, z, w)"),
    "gripper_qpos": (2, "m"),
}
#: The per-arm action entries (name, size, unit): OSC_POSE delta and gripper command; a
#: two-arm action is arm 0's, then arm 1's (robosuite's order).
ARM_ACTION = (
    ("eef_delta_pos", 3, "normalised (1 = 0.05 m)"),
    ("eef_delta_rot", 3, "normalised (1 = 0.5 rad)"),
    ("gripper", 1, "normalised (+1 closes)"),
)
#: The action modes: robosuite's OSC ``input_type`` values.
DELTA, ABSOLUTE = "delta", "absolute"
ACTION_MODES = (DELTA, ABSOLUTE)
#: The per-arm entries of an absolute action: the OSC's target pose of the grip site in the world
#: frame (robosuite's ``input_type="absolute"`` with ``input_ref_frame="world"``, as robomimic's
#: robosuite-1.4 ``abs`` datasets), then the same gripper command.
ARM_ABS_ACTION = (
    ("eef_target_pos", 3, "m (world frame)"),
    ("eef_target_rot", 3, "rad (axis-angle, world frame)"),
    ARM_ACTION[-1],
)
ARM_ACTIONS = {DELTA: ARM_ACTION, ABSOLUTE: ARM_ABS_ACTION}


def robot_keys(arm: int) -> tuple[str, ...]:
    """The robomimic low-dim keys of arm ``arm`` (``robot<arm>_eef_pos``, ...), in order."""
    return tuple(f"robot{arm}_{key}" for key in ARM_KEYS)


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
        max_episode_steps: Episode cap (Diffusion Policy's ``max_steps``).
        arms: Number of Panda arms (robosuite's ``robots``).
        env_configuration: robosuite's ``env_configuration`` of a two-arm env (``None``: the
            one-arm default).
        action_mode: ``"delta"`` or ``"absolute"`` (:data:`ACTION_MODES`).
    """

    env_id: str
    env_name: str
    dataset_name: str
    object_dim: int
    sim_state_dim: int
    max_episode_steps: int = MAX_EPISODE_STEPS
    arms: int = 1
    env_configuration: str | None = None
    action_mode: str = DELTA

    @property
    def arm_action(self) -> tuple[tuple[str, int, str], ...]:
        """The per-arm action entries (name, size, unit) of the task's action mode."""
        return ARM_ACTIONS[self.action_mode]

    @property
    def robot_keys(self) -> tuple[str, ...]:
        """The per-arm observation keys, arm 0 first."""
        return tuple(k for arm in range(self.arms) for k in robot_keys(arm))

    @property
    def eef_keys(self) -> tuple[str, ...]:
        """Each arm's end-effector position key (``robot<i>_eef_pos``), arm 0 first."""
        return tuple(f"robot{arm}_eef_pos" for arm in range(self.arms))

    @property
    def obs_keys(self) -> tuple[str, ...]:
        """The observation keys in Diffusion Policy's order: ``object``, then each arm's."""
        return (OBJECT_KEY, *self.robot_keys)

    @property
    def key_dims(self) -> dict[str, int]:
        """Observation key -> size."""
        arm_dims = [dim for dim, _ in ARM_KEYS.values()] * self.arms
        return {OBJECT_KEY: self.object_dim, **dict(zip(self.robot_keys, arm_dims, strict=True))}

    @property
    def obs_dim(self) -> int:
        """Size of the flat observation (DP's ``obs_dim``)."""
        return sum(self.key_dims.values())

    @property
    def action_dim(self) -> int:
        """Size of the action: an OSC_POSE command and a gripper command per arm, arm 0 first."""
        return sum(dim for _, dim, _ in self.arm_action) * self.arms


LIFT = RobomimicTask("KP/Lift-v0", "Lift", "lift", object_dim=10, sim_state_dim=32)
CAN = RobomimicTask("KP/Can-v0", "PickPlaceCan", "can", object_dim=14, sim_state_dim=71)
SQUARE = RobomimicTask(
    "KP/Square-v0", "NutAssemblySquare", "square", object_dim=14, sim_state_dim=45
)
TRANSPORT = RobomimicTask(
    "KP/Transport-v0",
    "TwoArmTransport",
    "transport",
    object_dim=41,
    sim_state_dim=115,
    max_episode_steps=LONG_MAX_EPISODE_STEPS,
    arms=2,
    # robosuite 1.5's name of robomimic's "single-arm-opposed": the arms face each other
    # across the table, one on each side (-y: robot0, +y: robot1).
    env_configuration="opposed",
)
TOOL_HANG = RobomimicTask(
    "KP/ToolHang-v0",
    "ToolHang",
    "tool_hang",
    object_dim=44,
    sim_state_dim=58,
    max_episode_steps=LONG_MAX_EPISODE_STEPS,
)
#: robosuite env name -> task (delta actions).
TASKS: dict[str, RobomimicTask] = {t.env_name: t for t in (LIFT, CAN, SQUARE, TRANSPORT, TOOL_HANG)}


def absolute_variant(task: RobomimicTask) -> RobomimicTask:
    """The absolute-action variant of a task: ``KP/<Task>Abs-v0``, datasets ``<task>_abs``."""
    name, version = task.env_id.rsplit("-", 1)
    return replace(
        task,
        env_id=f"{name}Abs-{version}",
        dataset_name=f"{task.dataset_name}_abs",
        action_mode=ABSOLUTE,
    )


#: robosuite env name -> absolute-action task: the one-arm tasks with a scripted expert.
ABS_TASKS: dict[str, RobomimicTask] = {t.env_name: absolute_variant(t) for t in (LIFT, CAN, SQUARE)}
#: action mode -> robosuite env name -> task.
TASKS_BY_MODE: dict[str, dict[str, RobomimicTask]] = {DELTA: TASKS, ABSOLUTE: ABS_TASKS}


def robomimic_outcome(info: Mapping[str, np.ndarray]) -> EpisodeOutcome:
    """Outcome of an episode: success if robosuite's success check held after any step."""
    success = bool(np.asarray(info["is_success"], dtype=bool).any())
    return EpisodeOutcome(success=success, score=float(success))


#: Diffusion Policy's low-dim robomimic runs execute 8 of 16 actions; robomimic's ph datasets hold
#: 200 demonstrations per task.
TRAINING_DEFAULTS = {"policy.n_action_steps": 8, "data.episodes": 200}
#: The scripted source imitating robomimic's multi-human data (`mh_expert`); robomimic's ph is the
#: registry's default ``"expert"`` source (datasets ``<task>_expert``).
MH_SOURCE = "mh"
MH_EPISODES = 300  # robomimic's mh datasets: 300 demonstrations per task (6 operators x 50)
ROBOMIMIC_SOURCE = "robomimic"  # the importer's source: robomimic's own HDF5 files
#: robosuite env name -> data source -> the task's column in the paper's Table I: robomimic's ph
#: data is what the scripted ``expert`` imitates, its mh the ``mh`` source; Tool Hang (ph only: a
#: scripted ph expert, no mh one) also trains on robomimic's own ph file. Imports of the other
#: tasks may be ph or mh: no column.
PAPER_COLUMNS = {
    LIFT.env_name: {EXPERT_SOURCE: "Lift (ph)", MH_SOURCE: "Lift (mh)"},
    CAN.env_name: {EXPERT_SOURCE: "Can (ph)", MH_SOURCE: "Can (mh)"},
    SQUARE.env_name: {EXPERT_SOURCE: "Square (ph)", MH_SOURCE: "Square (mh)"},
    TRANSPORT.env_name: {EXPERT_SOURCE: "Transport (ph)", MH_SOURCE: "Transport (mh)"},
    TOOL_HANG.env_name: {EXPERT_SOURCE: "Tool hang (ph)", ROBOMIMIC_SOURCE: "Tool hang (ph)"},
}


def eef_shape(task: RobomimicTask) -> tuple[int, ...]:
    """Shape of ``info["eef_pos"]``: ``(3,)`` for one arm, ``(arms, 3)`` (arm 0 first) else."""
    return (3,) if task.arms == 1 else (task.arms, 3)


def _spec(task: RobomimicTask, expert: str | None, mh_expert: str | None = None) -> TaskSpec:
    arm_units = [unit for _, unit in ARM_KEYS.values()] * task.arms
    units = {OBJECT_KEY: "m, quaternion", **dict(zip(task.robot_keys, arm_units, strict=True))}
    # One arm keeps the unprefixed names; two arms' entries are named robot<i>_<entry>.
    prefixes = [""] if task.arms == 1 else [f"robot{arm}_" for arm in range(task.arms)]
    return TaskSpec(
        env_id=task.env_id,
        entry_point="kan_policy.envs.robomimic.env:RobomimicEnv",
        kwargs={"env_name": task.env_name, "action_mode": task.action_mode},
        family="robomimic",
        dataset_name=task.dataset_name,
        control_dt=1.0 / CONTROL_FREQ,
        max_episode_steps=task.max_episode_steps,
        test_start_seed=TEST_START_SEED,
        test_episodes=TEST_EPISODES,
        observation=tuple(LayoutField(k, d, units[k]) for k, d in task.key_dims.items()),
        action=tuple(
            LayoutField(prefix + name, dim, unit)
            for prefix in prefixes
            for name, dim, unit in task.arm_action
        ),
        info_fields=(
            InfoField("is_success", (), "bool"),
            InfoField("eef_pos", eef_shape(task), "float64", "m"),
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
            scripted={MH_SOURCE: mh_expert} if mh_expert else {},
            episodes={MH_SOURCE: MH_EPISODES} if mh_expert else {},
            importers={
                ROBOMIMIC_SOURCE: "Import a robomimic HDF5 file (low-dim obs) with kan_policy.envs."
                "robomimic.hdf5_io.import_robomimic_hdf5(path, root=...)."
            },
            exporters={"robomimic-hdf5": "kan_policy.envs.robomimic.hdf5_io:export_robomimic_hdf5"},
        ),
        plot=PlotSpec(),
        training_defaults=TRAINING_DEFAULTS,
        paper_columns={"I": PAPER_COLUMNS[task.env_name]},
    )


def _experts(name: str, ph_module: str = "expert") -> tuple[str, str]:
    """The ph and mh experts of a task (``"Lift"`` -> ``LiftExpert``, ``LiftMHExpert``)."""
    package = "kan_policy.envs.robomimic"
    return f"{package}.{ph_module}:{name}Expert", f"{package}.mh_expert:{name}MHExpert"


LIFT_TASK = register_task(_spec(LIFT, *_experts("Lift")))
CAN_TASK = register_task(_spec(CAN, *_experts("Can")))
SQUARE_TASK = register_task(_spec(SQUARE, *_experts("Square")))
TRANSPORT_TASK = register_task(_spec(TRANSPORT, *_experts("Transport", "transport_expert")))
# A scripted ph expert (no mh one); robomimic's HDF5 files can still be imported.
TOOL_HANG_TASK = register_task(
    _spec(TOOL_HANG, "kan_policy.envs.robomimic.tool_hang_expert:ToolHangExpert")
)
# The same experts emit absolute target poses in an absolute-action env.
LIFT_ABS_TASK = register_task(_spec(ABS_TASKS[LIFT.env_name], *_experts("Lift")))
CAN_ABS_TASK = register_task(_spec(ABS_TASKS[CAN.env_name], *_experts("Can")))
SQUARE_ABS_TASK = register_task(_spec(ABS_TASKS[SQUARE.env_name], *_experts("Square")))
