"""The task registry: one frozen, validated description per registered env id.

Everything outside a task's own sub-package (``envs/<family>/``) learns about the task here:
its Gymnasium id and constructor, control period and episode cap, test seeds, observation and
action layout, which per-step ``info`` entries are recorded and how an episode's outcome is read
from them (with the stage counts whose rates evaluations report as Succ-k), which entry holds
the end-effector position(s) for the trajectory metrics (and in which unit), where
demonstrations come from, what a trajectory plot draws and which columns of the KAN Policy
paper's tables it is.

A family registers its tasks when its package is imported (``kan_policy.envs`` imports the
built-in ones); a user registers their own with :func:`register_task`. This module is light
(standard library and numpy): ``kan_policy.envs`` imports it at package import time.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import numpy as np
from gymnasium.envs.registration import register, registry


@dataclass(frozen=True)
class LayoutField:
    """A named slice of a flat observation or action vector.

    Attributes:
        name: Name; for a dict observation space also the key of the entry that is flattened.
        dim: Number of entries (>= 1).
        unit: Unit of the entries, e.g. ``"px"``, ``"rad"``, ``"m"``.
    """

    name: str
    dim: int
    unit: str

    def __post_init__(self) -> None:
        _check_name("LayoutField.name", self.name)
        if isinstance(self.dim, bool) or not isinstance(self.dim, int) or self.dim < 1:
            raise ValueError(
                f"LayoutField {self.name!r}: dim must be an int >= 1, got {self.dim!r}"
            )


@dataclass(frozen=True)
class InfoField:
    """A per-step ``info`` entry recorded by ``make_env`` and in demonstration datasets.

    Attributes:
        key: The ``info`` key.
        shape: Shape of one step's value (``()`` for a scalar).
        dtype: NumPy dtype name, e.g. ``"float64"`` or ``"bool"``.
        unit: Unit of the value (``"1"``: dimensionless).
    """

    key: str
    shape: tuple[int, ...]
    dtype: str
    unit: str = "1"

    def __post_init__(self) -> None:
        _check_name("InfoField.key", self.key)
        object.__setattr__(self, "shape", tuple(int(d) for d in self.shape))
        try:
            np.dtype(self.dtype)
        except TypeError as err:
            raise ValueError(f"InfoField {self.key!r}: unknown dtype {self.dtype!r}") from err


@dataclass(frozen=True)
class EpisodeOutcome:
    """What an episode achieved, as the task defines it.

    Attributes:
        success: Whether the task was solved.
        score: Per-episode task score in ``[0, 1]``.
        progress_max: Largest per-step progress in ``[0, 1]`` (Push-T: goal coverage); ``NaN``
            for tasks without one.
        stages_completed: Number of stages (e.g. subtasks) the episode completed, in
            ``0..TaskSpec.stage_count``; ``None`` for tasks that count none.
    """

    success: bool
    score: float
    progress_max: float = math.nan
    stages_completed: int | None = None

    def __post_init__(self) -> None:
        count = self.stages_completed
        if count is None:
            return
        if isinstance(count, (bool, np.bool_)) or not isinstance(count, (int, np.integer)):
            raise TypeError(
                f"EpisodeOutcome.stages_completed must be an int or None, got {count!r}"
            )
        if count < 0:
            raise ValueError(f"EpisodeOutcome.stages_completed must be >= 0, got {count}")
        object.__setattr__(self, "stages_completed", int(count))


#: ``outcome(info)`` with ``info[key]`` the ``(T, *shape)`` values after each step of one episode.
OutcomeRule = Callable[[Mapping[str, np.ndarray]], EpisodeOutcome]

#: Source name of the demonstrations of a task's default scripted expert (``DemoSource.expert``).
EXPERT_SOURCE = "expert"


@dataclass(frozen=True)
class DemoSource:
    """Where a task's demonstrations come from.

    A dataset's source is ``"expert"`` (:data:`EXPERT_SOURCE`: the default expert's), one of
    ``scripted`` (other scripted experts, e.g. robomimic's ``"mh"``) or one of ``importers``;
    the three sets of names are disjoint.

    Attributes:
        expert: The scripted expert, ``"module:attribute"`` or the object: a picklable callable
            ``expert(seed) -> DemoPolicy`` (a class works) with a ``VERSION`` string; ``None``
            if the task has none.
        scripted: Further scripted experts: source name (e.g. ``"mh"``) -> an expert as
            ``expert``; collected like it (``collect_demos(..., source=name)``).
        importers: Dataset source name (e.g. ``"human"``) -> how to import it (shown in the
            message when such a dataset is missing).
        env_kwargs: ``gym.make`` keyword arguments of the env the expert's demonstrations are
            collected in (e.g. an episode that ends after fewer subtasks than an evaluation's);
            arguments passed to the collection override them.
        exporters: Public file format name (e.g. ``"robomimic-hdf5"``) -> ``"module:function"``
            or the callable ``export(dataset_dir, out, *, overwrite) -> Path`` writing one of
            the task's ``kp:`` datasets in that format (``kan-policy export``).
        episodes: Source name -> its dataset size (e.g. robomimic's 300 ``mh`` demos): the
            recipes' ``data.episodes`` and ``kan-policy collect``'s default for that source; a
            source not listed has the task's ``training_defaults["data.episodes"]``.
    """

    expert: str | Callable[..., Any] | None = None
    scripted: Mapping[str, str | Callable[..., Any]] = field(default_factory=dict)
    importers: Mapping[str, str] = field(default_factory=dict)
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    exporters: Mapping[str, str | Callable[..., Any]] = field(default_factory=dict)
    episodes: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("scripted", "importers", "env_kwargs", "exporters", "episodes"):
            object.__setattr__(self, name, dict(getattr(self, name)))
        for kind in ("scripted", "importers"):
            if EXPERT_SOURCE in getattr(self, kind):
                raise ValueError(
                    f"DemoSource.{kind}: {EXPERT_SOURCE!r} is the source name of DemoSource.expert"
                )
            for name in getattr(self, kind):
                _check_name(f"DemoSource.{kind} source name", name)
        both = sorted(set(self.scripted) & set(self.importers))
        if both:
            raise ValueError(f"DemoSource: sources {both} are both scripted and imported")
        sources = (EXPERT_SOURCE, *self.scripted, *self.importers)
        for name, count in self.episodes.items():
            if name not in sources:
                raise ValueError(f"DemoSource.episodes: {name!r} is not one of {sources}")
            if isinstance(count, bool) or not isinstance(count, int) or count < 1:
                raise ValueError(f"DemoSource.episodes[{name!r}]: an int >= 1, not {count!r}")


@dataclass(frozen=True)
class PlotSpec:
    """What a trajectory plot draws under the end-effector paths.

    Attributes:
        extent: ``(x_min, x_max, y_min, y_max)`` in the task's length unit, or ``None`` (fit
            the data).
        goal: ``"module:function"`` or a callable returning the goal outline ``(N, 2)``, or None.
        invert_y: Image coordinates (y down).
    """

    extent: tuple[float, float, float, float] | None = None
    goal: str | Callable[[], np.ndarray] | None = None
    invert_y: bool = False


@dataclass(frozen=True)
class TaskSpec:
    """Everything the rest of the code needs to know about one registered task.

    Attributes:
        env_id: Gymnasium id, e.g. ``"KP/<Name>-v0"``.
        entry_point: ``"module:Class"`` or a callable that builds the Gymnasium env.
        kwargs: Constructor keyword arguments of this id.
        family: Name of the env family (the sub-package), e.g. the task's name.
        dataset_name: Base name of its datasets (a dataset is ``"<dataset_name>_<source>"``).
        control_dt: Control period in seconds.
        max_episode_steps: Episode cap in control steps (Gymnasium's ``TimeLimit``).
        test_start_seed: Reset seed of the first test episode.
        test_episodes: Number of test episodes (seeds ``test_start_seed + i``).
        observation: Layout of the flat observation vector, in order (a dict observation space
            is flattened in this order).
        action: Layout of the action vector.
        info_fields: The per-step ``info`` entries recorded (TorchRL envs and datasets).
        state_keys: ``info`` keys concatenated (in order, before each step) into the
            privileged ``state`` column of a dataset.
        demo_info_keys: ``info`` keys recorded after each step as dataset columns
            ``next.<key>``; None: all ``info_fields``.
        outcome: ``"module:function"`` or an :data:`OutcomeRule` reading ``info_fields``.
        end_effector_key: The ``info`` key whose values are the end-effector positions of the
            trajectory metrics: ``(2|3,)`` for one end effector, or ``(E, 2|3)`` for ``E`` of
            them (e.g. a two-arm task's ``(2, 3)``, arm 0 first), whose paths the metrics
            measure one by one and average (see ``end_effector_count``).
        length_unit: Unit of those positions (``"px"``, ``"m"``).
        speed_epsilon: ``v_ε`` of the curvature metric, ``length_unit``/s.
        min_speed: Speed gate of the gated curvature, ``length_unit``/s.
        demos: Where demonstrations come from.
        plot: What trajectory plots draw.
        training_defaults: Offline-recipe settings of this task, as dotted keys of the recipe
            schema (``{"policy.n_action_steps": 8, "data.episodes": 200}``): they replace the
            schema's defaults where neither the variant's config file nor the user sets the key
            (checked against the schema when a recipe composes its config).
        video_kwargs: ``gym.make`` keyword arguments an evaluation adds when it records videos
            (e.g. Push-T's ``{"render_size": 256}``: its default 96 px frames are too small to
            watch); ``{}``: the env's own rendering defaults.
        stage_count: Number of stages (e.g. subtasks) an episode can complete, the most its
            outcome's ``stages_completed`` can be; ``0``: the outcome counts none.
        success_levels: Stage counts ``k`` whose success rates (share of the episodes with at
            least ``k`` stages completed, the paper's Succ-k) evaluations report, increasing,
            each in ``1..stage_count``; ``()``: none.
        paper_columns: The KAN Policy paper's table columns this task is (comparisons put the
            paper's numbers beside ours): table name (``"I"``, ``"IV"``) -> the column's name
            in the paper's data (``"Push Cup"``), or -> data source -> column name where the
            column depends on the demonstrations (``{"expert": "Lift (ph)", "mh": "Lift
            (mh)"}``; the sources are the task's, see ``demos``); ``{}``: none.
    """

    env_id: str
    entry_point: str | Callable[..., Any]
    family: str
    dataset_name: str
    control_dt: float
    max_episode_steps: int
    test_start_seed: int
    test_episodes: int
    observation: tuple[LayoutField, ...]
    action: tuple[LayoutField, ...]
    info_fields: tuple[InfoField, ...]
    outcome: str | OutcomeRule
    end_effector_key: str
    length_unit: str
    speed_epsilon: float
    min_speed: float
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    state_keys: tuple[str, ...] = ()
    demo_info_keys: tuple[str, ...] | None = None
    demos: DemoSource = field(default_factory=DemoSource)
    plot: PlotSpec = field(default_factory=PlotSpec)
    training_defaults: Mapping[str, Any] = field(default_factory=dict)
    video_kwargs: Mapping[str, Any] = field(default_factory=dict)
    stage_count: int = 0
    success_levels: tuple[int, ...] = ()
    paper_columns: Mapping[str, str | Mapping[str, str]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "kwargs", dict(self.kwargs))
        object.__setattr__(self, "training_defaults", dict(self.training_defaults))
        object.__setattr__(self, "video_kwargs", dict(self.video_kwargs))
        if self.demo_info_keys is None:
            object.__setattr__(self, "demo_info_keys", tuple(f.key for f in self.info_fields))
        names = ("observation", "action", "info_fields", "state_keys", "demo_info_keys")
        for name in (*names, "success_levels"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        where = f"task {self.env_id!r}"
        if not isinstance(self.env_id, str) or not self.env_id:
            raise ValueError(f"TaskSpec.env_id must be a non-empty str, got {self.env_id!r}")
        _check_name(f"{where}: dataset_name", self.dataset_name)
        if not (isinstance(self.control_dt, (int, float)) and self.control_dt > 0):
            raise ValueError(f"{where}: control_dt must be > 0 s, got {self.control_dt!r}")
        integers = (
            ("max_episode_steps", 1),
            ("test_start_seed", 0),
            ("test_episodes", 1),
            ("stage_count", 0),
        )
        for name, low in integers:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{where}: {name} must be an int >= {low}, got {value!r}")
        _check_success_levels(where, self.success_levels, self.stage_count)
        sources = (EXPERT_SOURCE, *self.demos.scripted, *self.demos.importers)
        object.__setattr__(
            self, "paper_columns", _checked_paper_columns(where, self.paper_columns, sources)
        )
        for name in ("speed_epsilon", "min_speed"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{where}: {name} must be >= 0, got {getattr(self, name)!r}")
        for key in self.training_defaults:
            if not isinstance(key, str) or "." not in key or "=" in key or key != key.strip():
                raise ValueError(
                    f"{where}: training_defaults keys must be dotted recipe keys such as "
                    f"'data.episodes', got {key!r}"
                )
        if not self.observation or not self.action:
            raise ValueError(f"{where}: observation and action layouts must not be empty")
        for layout in ("observation", "action"):
            names = [f.name for f in getattr(self, layout)]
            if len(set(names)) != len(names):
                raise ValueError(f"{where}: {layout} field names repeat: {names}")
        keys = [f.key for f in self.info_fields]
        if len(set(keys)) != len(keys):
            raise ValueError(f"{where}: info_fields keys repeat: {keys}")
        needs = {
            "end_effector_key": [self.end_effector_key],
            "state_keys": self.state_keys,
            "demo_info_keys": self.demo_info_keys,
        }
        for name, needed in needs.items():
            unknown = [k for k in needed if k not in keys]
            if unknown:
                raise ValueError(f"{where}: {name} {unknown} must be among info_fields {keys}")
        ee_shape = self.info_field(self.end_effector_key).shape
        if not (ee_shape[-1:] in ((2,), (3,)) and len(ee_shape) in (1, 2) and min(ee_shape) >= 1):
            raise ValueError(
                f"{where}: end effector {self.end_effector_key!r} must have shape (2,) or (3,) "
                f"(one end effector) or (E, 2|3) (E of them), got {ee_shape}"
            )

    @property
    def end_effector_count(self) -> int:
        """Number of end-effector paths the trajectory metrics measure (1, or ``E``)."""
        shape = self.info_field(self.end_effector_key).shape
        return shape[0] if len(shape) == 2 else 1

    @property
    def obs_dim(self) -> int:
        """Size of the flat observation vector."""
        return sum(f.dim for f in self.observation)

    @property
    def action_dim(self) -> int:
        """Size of the action vector."""
        return sum(f.dim for f in self.action)

    @property
    def state_dim(self) -> int:
        """Size of the privileged ``state`` column (0 without ``state_keys``)."""
        return sum(int(np.prod(self.info_field(k).shape, dtype=np.int64)) for k in self.state_keys)

    @property
    def test_seeds(self) -> range:
        """The test reset seeds, in order."""
        return range(self.test_start_seed, self.test_start_seed + self.test_episodes)

    def info_field(self, key: str) -> InfoField:
        """The declared info field ``key``.

        Raises:
            KeyError: ``key`` is not declared.
        """
        for info in self.info_fields:
            if info.key == key:
                return info
        raise KeyError(f"task {self.env_id!r} declares no info field {key!r}")

    def paper_column(self, table: str, source: str = EXPERT_SOURCE) -> str | None:
        """The paper's column of ``table`` this task is when trained on ``source`` demonstrations.

        Returns:
            The column name, or ``None`` if the task is in no column of ``table`` for ``source``.
        """
        column = self.paper_columns.get(table)
        return column.get(source) if isinstance(column, Mapping) else column

    def episode_outcome(self, info: Mapping[str, np.ndarray]) -> EpisodeOutcome:
        """The outcome of one episode from its per-step info values ``(T, *shape)``.

        Raises:
            ValueError: The rule's ``stages_completed`` is ``None`` although the task declares
                a ``stage_count``, is given although it declares none, or exceeds it.
        """
        outcome = resolve(self.outcome)(info)
        count = outcome.stages_completed
        if (count is None) != (self.stage_count == 0) or (count or 0) > self.stage_count:
            raise ValueError(
                f"task {self.env_id!r}: its outcome rule gave stages_completed={count!r}; the "
                f"task declares stage_count={self.stage_count} (0: the rule must give None)"
            )
        return outcome

    def layout_metadata(self) -> dict[str, Any]:
        """JSON-able observation/action layout (written into dataset metadata)."""
        return {
            "observation_layout": [dataclasses.asdict(f) for f in self.observation],
            "action_layout": [dataclasses.asdict(f) for f in self.action],
        }


_TASKS: dict[str, TaskSpec] = {}
_DEFAULT_TASK: list[str] = []


def register_task(spec: TaskSpec, *, default: bool = False, replace: bool = False) -> TaskSpec:
    """Register a task (and its Gymnasium id, unless Gymnasium knows that id already).

    Args:
        spec: The task.
        default: Make it the task that commands and recipes use when no env is named.
        replace: Allow replacing a registered task of the same id.

    Returns:
        ``spec``.

    Raises:
        ValueError: The id is registered already and ``replace`` is False, or another task has
            the same dataset name.
    """
    if not isinstance(spec, TaskSpec):
        raise TypeError(f"register_task needs a TaskSpec, got {type(spec).__name__}")
    if spec.env_id in _TASKS and not replace:
        raise ValueError(f"task {spec.env_id!r} is registered already (pass replace=True)")
    clash = [t.env_id for t in _TASKS.values() if t.dataset_name == spec.dataset_name]
    if clash and clash != [spec.env_id]:
        raise ValueError(
            f"task {spec.env_id!r}: dataset_name {spec.dataset_name!r} is {clash[0]}'s"
        )
    _TASKS[spec.env_id] = spec
    if spec.env_id not in registry:
        register(
            id=spec.env_id,
            entry_point=spec.entry_point,
            max_episode_steps=spec.max_episode_steps,
            kwargs=dict(spec.kwargs),
        )
    if default or not _DEFAULT_TASK:
        _DEFAULT_TASK[:] = [spec.env_id]
    return spec


def unregister_task(env_id: str) -> None:
    """Remove a task and its Gymnasium id (tests that register their own tasks clean up)."""
    _TASKS.pop(env_id, None)
    registry.pop(env_id, None)
    if [env_id] == _DEFAULT_TASK:
        _DEFAULT_TASK[:] = list(_TASKS)[:1]


def registered_tasks() -> tuple[str, ...]:
    """The registered env ids, sorted."""
    return tuple(sorted(_TASKS))


def default_task_id() -> str:
    """The id used when a command or recipe names no env."""
    if not _DEFAULT_TASK:
        raise ValueError("no task is registered")
    return _DEFAULT_TASK[0]


def get_task(env_id: str) -> TaskSpec:
    """The registered task of ``env_id``.

    As in ``gym.make``, ``"module:id"`` imports ``module`` first (which registers ``id``).

    Raises:
        ValueError: ``env_id`` is not registered (the message lists the registered ids).
    """
    if isinstance(env_id, str) and ":" in env_id:
        module, _, env_id = env_id.rpartition(":")
        if env_id not in _TASKS:
            importlib.import_module(module)
    try:
        return _TASKS[env_id]
    except (KeyError, TypeError):
        raise ValueError(
            f"env_id {env_id!r} is not a registered task; registered: {list(registered_tasks())}"
        ) from None


def resolve(target: str | Callable[..., Any]) -> Any:
    """The object a ``"module:attribute"`` string names (a non-string is returned as is)."""
    if not isinstance(target, str):
        return target
    module, _, attribute = target.partition(":")
    if not attribute:
        raise ValueError(f"expected 'module:attribute', got {target!r}")
    return getattr(importlib.import_module(module), attribute)


def flatten_observation(task: TaskSpec, observation: Any) -> np.ndarray:
    """A flat observation vector: a dict observation concatenated in the task's layout order.

    Args:
        task: The task.
        observation: The env's observation (an array, or a mapping keyed by layout names).

    Returns:
        ``(obs_dim,)`` float64.
    """
    if isinstance(observation, Mapping):
        parts: Sequence[Any] = [np.ravel(observation[f.name]) for f in task.observation]
        return np.concatenate(parts).astype(np.float64)
    return np.asarray(observation, dtype=np.float64)


def _check_success_levels(where: str, levels: tuple[int, ...], stage_count: int) -> None:
    valid = all(isinstance(k, int) and not isinstance(k, bool) for k in levels) and all(
        1 <= k <= stage_count for k in levels
    )
    if not valid or any(a >= b for a, b in pairwise(levels)):
        raise ValueError(
            f"{where}: success_levels must be increasing ints in 1..stage_count "
            f"({stage_count}), got {levels!r}"
        )


def _checked_paper_columns(
    where: str, columns: object, sources: tuple[str, ...]
) -> dict[str, str | dict[str, str]]:
    """``paper_columns`` as plain dicts, with non-empty names and the task's own sources."""

    def is_name(value: object) -> bool:
        return isinstance(value, str) and bool(value) and value == value.strip()

    if not isinstance(columns, Mapping):
        raise ValueError(f"{where}: paper_columns must be a mapping, got {columns!r}")
    checked: dict[str, str | dict[str, str]] = {}
    for table, column in columns.items():
        if isinstance(column, Mapping):
            unknown = [s for s in column if s not in sources]
            if unknown or not column:
                raise ValueError(
                    f"{where}: paper_columns[{table!r}] maps data sources of the task "
                    f"{sources} to columns, got {dict(column)!r}"
                )
            names = list(column.values())
            column = dict(column)
        else:
            names = [column]
        if not is_name(table) or not all(is_name(name) for name in names):
            raise ValueError(
                f"{where}: paper_columns maps table names to column names (non-empty str), "
                f"got {table!r}: {column!r}"
            )
        checked[table] = column
    return checked


def _check_name(what: str, value: object) -> None:
    if not isinstance(value, str) or not value or not value.replace("_", "a").isalnum():
        raise ValueError(f"{what} must be a non-empty identifier-like str, got {value!r}")
