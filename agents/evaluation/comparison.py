"""Reproduce one of the paper's tables (``--table I|II|III|IV``) on one task under one protocol.

    kan-policy compare --seeds 0 1 2 --preset cpu --episodes 50 --out outputs/compare
    kan-policy compare --table II --seeds 0 --out outputs/table_ii   # BET, IBC, DP-C +Group-KAN
    kan-policy compare --table I --env KP/Can-v0 --override data.source=mh   # Table I, Can (mh)
    kan-policy compare --table IV --env KP/RM65Sort-v0 --seeds 0 1 2          # real-world Sort
    kan-policy compare --preset paper --device cuda --steps 100000 --snapshots 10

(``python recipes/compare.py`` is the same command.) The task (``--env``) must be a column of
the table: tasks declare theirs (``TaskSpec.paper_columns``; robomimic's ph or mh column by
``data.source``), and the paper's numbers of that column stand beside ours. Every variant is
trained by :func:`~kan_policy.agents.training.offline_run.run` (the body of ``kan-policy
train``) on the same demonstrations, with the same training seeds and step budget, saving
``--snapshots`` EMA snapshots per run. Each snapshot is evaluated on the same test seeds (the
final one by the recipe itself, the earlier ones here, resumably). The paper's protocol then
selects checkpoints per training seed (headline: mean of the top-k by test score; also max and
last) and averages over seeds. Writes to ``--out``: ``table.md`` (the table's layout, relative
improvements, the paper's numbers beside ours, claim verdicts, settings and wall time),
``results.json``/``.csv`` (every episode), ``protocol.json``, ``trajectories.png`` (best
checkpoint of the first seed of each variant; robot tasks' 3-D paths also in
``trajectories_3d.png``) and ``metrics.png``. Rerunning the same command resumes training and
evaluation where they stopped. Extra recipe settings go through ``--override KEY=VALUE`` (Hydra
syntax, applied to every variant).
"""

from __future__ import annotations

import argparse
import dataclasses
import fcntl
import json
import math
import os
import platform
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import torch
from hydra.errors import HydraException
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from kan_policy.agents.evaluation.bootstrap import render_intervals_markdown
from kan_policy.agents.evaluation.paper_tables import (
    CLAIM_METRICS,
    CLAIM_SCOPES,
    PAPER_TABLES,
    TABLE_CLAIMS,
    PaperColumn,
    paper_claims,
    paper_column,
    paper_columns,
    paper_table_rows,
)
from kan_policy.agents.evaluation.protocol import (
    HEADLINE_RULE,
    SELECTION_RULES,
    TABLE_METRICS,
    ProtocolResult,
    evaluate_protocol,
    format_number,
    render_table_markdown,
    select_checkpoints,
    summarise_checkpoints,
    with_level_metrics,
)
from kan_policy.agents.evaluation.records import (
    EpisodeRecord,
    load_records_json,
    save_records_csv,
    save_records_json,
)
from kan_policy.agents.evaluation.reports import write_protocol_bars, write_trajectory_figure
from kan_policy.agents.evaluation.snapshot_evaluation import (
    EvaluationSettings,
    ResultsFolder,
    add_rollout_arguments,
    add_runtime_arguments,
    evaluate_snapshot,
    load_snapshot,
    non_negative_int,
    positive_int,
    set_threads,
)
from kan_policy.agents.training.config_schema import validate
from kan_policy.agents.training.hydra_entry import compose_config
from kan_policy.agents.training.offline_run import run
from kan_policy.agents.training.run_setup import make_demonstrations
from kan_policy.agents.variants import (
    VARIANTS,
    comparison_pairs,
    get_variant,
    table_variants,
    variant_label,
)
from kan_policy.envs.task_registry import (
    EXPERT_SOURCE,
    default_task_id,
    get_task,
    registered_tasks,
)
from kan_policy.modules.denoiser_factory import PRESET_NAMES

WALL_TIME_FILE = "wall_time.json"


@dataclass(frozen=True)
class ComparisonPlan:
    """What to train and how to evaluate it.

    Attributes:
        variants: Recipe names (``dp_c``, ``kp_c``, ``dp_t``, ``kp_t``, ablations).
        seeds: Training seeds (the same for every variant).
        steps: Optimisation steps per run (``None``: the recipes' default).
        preset: Model size preset, ``"cpu"`` or ``"paper"``.
        snapshots: Snapshots evaluated per run (evenly spaced, the last one included).
        top_k: ``k`` of the headline top-k selection.
        evaluation: Test episodes and sampling (the same for every snapshot).
        out: Output folder (runs go to ``out/runs/<variant>/seed<seed>``).
        device: Torch device.
        threads: Torch intra-op threads (``0``: torch's default).
        overrides: Extra Hydra overrides, e.g. ``("data.episodes=50",)``; a ``variant:`` prefix
            limits one to that variant (``"dp_t:+model.overrides.n_layer=2"``).
        env: Registered task of every run (``""``: the recipes' default, or an ``env=``
            override's).
    """

    variants: tuple[str, ...]
    seeds: tuple[int, ...]
    steps: int | None
    preset: str
    snapshots: int
    top_k: int
    evaluation: EvaluationSettings
    out: Path
    device: str = "cpu"
    threads: int = 0
    overrides: tuple[str, ...] = field(default_factory=tuple)
    env: str = ""

    def __post_init__(self) -> None:
        if not self.variants or len(set(self.variants)) != len(self.variants):
            raise ValueError(f"variants must be distinct and not empty, got {self.variants}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds must be distinct and not empty, got {self.seeds}")
        if self.steps is not None and self.snapshots > self.steps:
            raise ValueError(f"snapshots ({self.snapshots}) must be <= steps ({self.steps})")

    def run_dir(self, variant: str, seed: int) -> Path:
        """Folder of one training run."""
        return run_folder(self.out, variant, seed)


def run_folder(out: Path, variant: str, seed: int) -> Path:
    """``out/runs/<variant>/seed<seed>``: where a comparison (or a learning curve) keeps a run."""
    return out / "runs" / variant / f"seed{seed}"


# ----------------------------------------------------------------------------- training


def compose_run_config(plan: ComparisonPlan, variant: str, seed: int) -> DictConfig:
    """The config of one run: the variant's training config + overrides.

    Evaluation settings are the plan's, snapshots are evenly spaced, and the periodic
    evaluation during training is off (every snapshot is evaluated afterwards on all test seeds).
    """
    settings = plan.evaluation
    num_envs = min(settings.num_envs, settings.episodes or settings.num_envs)
    overrides = [
        f"seed={seed}",
        f"model.preset={plan.preset}",
        f"run_dir={plan.run_dir(variant, seed)}",
        f"device={plan.device}",
        f"threads={plan.threads}",
        *[
            f"eval.{name}={getattr(settings, name)}"  # None: the config's (the task's) own
            for name in ("episodes", "start_seed", "max_steps")
            if getattr(settings, name) is not None
        ],
        f"eval.num_envs={num_envs}",
        "eval.during_training_episodes=0",
        *([f"train.steps={plan.steps}"] if plan.steps is not None else []),
        *([f"env={plan.env}"] if plan.env else []),
        *overrides_for(variant, plan.overrides),
    ]
    cfg = compose_config(variant, overrides)
    cfg.train.eval_interval = math.ceil(cfg.train.steps / plan.snapshots)
    if plan.snapshots > cfg.train.steps:
        raise ValueError(f"snapshots ({plan.snapshots}) must be <= train.steps ({cfg.train.steps})")
    validate(cfg)  # fail before the first run trains, not at the third
    return cfg


def overrides_for(variant: str, overrides: Sequence[str]) -> list[str]:
    """The overrides that apply to ``variant``: unprefixed ones and ``"<variant>:..."`` ones."""
    chosen = []
    for override in overrides:
        prefix, colon, rest = override.partition(":")
        if colon and "=" not in prefix and prefix in VARIANTS:
            if prefix == variant:
                chosen.append(rest)
        else:
            chosen.append(override)
    return chosen


def final_records_path(run_dir: Path) -> Path:
    """Where ``offline_recipe.run`` writes the evaluation of the final (``last``) snapshot."""
    return run_dir / "eval" / "results.json"


def train_if_needed(cfg: DictConfig, settings: EvaluationSettings) -> list[EpisodeRecord] | None:
    """Train (or resume) one run and return the recipe's records of its final snapshot.

    A run whose final evaluation already covers the test seeds is not touched again.

    Returns:
        The records, or ``None`` if training was interrupted before the end.
    """
    path = final_records_path(Path(cfg.run_dir))
    if path.exists():
        records = load_records_json(path)
        if sorted(r.seed for r in records) == list(settings.seeds):
            return records
    if run(cfg) is None:
        return None
    return load_records_json(path)


def intermediate_snapshots(run_dir: Path, final_step: int, interval: int) -> list[Path]:
    """The run's ``step_*.ckpt`` snapshots of the plan before the final step (that one is ``last``).

    Only the multiples of ``interval`` (the plan's spacing) count: a folder trained with more
    snapshots than ``--snapshots`` asks for is evaluated at the plan's steps, not at all of them.
    Steps of the plan that are not on disk (trained with another spacing) are reported.
    """
    on_disk = {
        int(path.stem.removeprefix("step_")): path
        for path in (run_dir / "snapshots").glob("step_*.ckpt")
    }
    wanted = range(interval, final_step, interval)
    missing = [step for step in wanted if step not in on_disk]
    if missing:
        print(f"{run_dir}: no snapshot of step(s) {missing} on disk; evaluating the others")
    return [on_disk[step] for step in wanted if step in on_disk]


@dataclass
class WallClock:
    """Seconds spent per phase, accumulated over every session of one ``--out`` folder.

    A rerun that resumes adds its own time, and processes that share ``--out`` (variants run in
    parallel) each add theirs: the file is updated under a lock by adding this session's time to
    what is stored, never by overwriting it. The total is therefore the summed time of all
    sessions and processes (with two processes side by side, about twice the elapsed time).

    Attributes:
        training: Training plus the recipe's evaluation of the final snapshot, s.
        evaluation: Evaluation of the earlier snapshots, s.
        sessions: Number of sessions (processes) accumulated.
    """

    training: float = 0.0
    evaluation: float = 0.0
    sessions: int = 0

    @property
    def total(self) -> float:
        """All phases, s."""
        return self.training + self.evaluation

    @classmethod
    def load(cls, path: Path) -> WallClock:
        """The clock stored at ``path`` (zero if the file does not exist)."""
        if not path.exists():
            return cls()
        try:
            return cls(**json.loads(path.read_text()))
        except (json.JSONDecodeError, TypeError) as error:
            raise ValueError(f"{path}: not a wall-time file ({error})") from error

    def add_to(self, path: Path) -> WallClock:
        """Add this session's time to the clock stored at ``path``; returns the new total.

        Raises:
            ValueError: If ``path`` is not a wall-time file (it is left as it is).
        """
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.with_name(path.name + ".lock").open("w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            stored = WallClock.load(path)
            merged = WallClock(
                training=stored.training + self.training,
                evaluation=stored.evaluation + self.evaluation,
                sessions=stored.sessions + self.sessions,
            )
            tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps(dataclasses.asdict(merged)))
            tmp.replace(path)
        return merged


class TrainingInterruptedError(Exception):
    """Training stopped before its last step (Ctrl-C caught by the trainer)."""


def train_and_evaluate(
    plan: ComparisonPlan,
    configs: Mapping[tuple[str, int], DictConfig],
    *,
    clock: WallClock,
    progress: bool = True,
) -> list[EpisodeRecord]:
    """Train every run, then evaluate its earlier snapshots on the test seeds.

    Args:
        plan: The comparison.
        configs: ``(variant, seed)`` → recipe config of the run.
        clock: Accumulates the time spent (also when interrupted).
        progress: Show progress bars.

    Returns:
        Every episode record of every run.

    Raises:
        TrainingInterruptedError: If a run's training was stopped early.
    """
    records: list[EpisodeRecord] = []
    for (variant, seed), cfg in configs.items():
        print(f"=== {variant_label(variant)} seed {seed}: {cfg.run_dir}")
        tic = time.perf_counter()
        try:
            final = train_if_needed(cfg, plan.evaluation)
        finally:
            clock.training += time.perf_counter() - tic
        if final is None:
            raise TrainingInterruptedError(cfg.run_dir)
        records += final
        tic = time.perf_counter()
        folder = ResultsFolder(Path(cfg.run_dir) / "eval" / "snapshots")
        try:
            for path in intermediate_snapshots(
                Path(cfg.run_dir), cfg.train.steps, cfg.train.eval_interval
            ):
                snapshot = load_snapshot(path, expected_env_id=cfg.env, device=cfg.device)
                snapshot_records, _ = evaluate_snapshot(
                    snapshot, folder, plan.evaluation, progress=progress
                )
                records += snapshot_records
        finally:
            clock.evaluation += time.perf_counter() - tic
    return records


# ----------------------------------------------------------------------------- the paper's columns


def covered_tasks(table: str) -> dict[str, tuple[str, ...]]:
    """Registered tasks that are columns of the paper's ``table`` -> the names of those columns."""
    covered = {}
    for env_id in registered_tasks():
        declared = get_task(env_id).paper_columns.get(table)
        if isinstance(declared, Mapping):
            covered[env_id] = tuple(declared.values())
        elif declared is not None:
            covered[env_id] = (declared,)
    return covered


def table_column(table: str, env_id: str, source: str = EXPERT_SOURCE) -> PaperColumn:
    """The column of the paper's ``table`` that ``env_id`` trained on ``source`` data is.

    Raises:
        ValueError: An unknown table, a task the table does not cover (the message names the
            tasks it covers), a data source the task has no column of it for, or a column the
            task declares but the paper's table lacks.
    """
    names = paper_columns(table)  # raises on an unknown table
    task = get_task(env_id)
    column = task.paper_column(table, source)
    declared = task.paper_columns.get(table)
    if column is None and isinstance(declared, Mapping):
        options = ", ".join(f"data.source={s} ({c})" for s, c in declared.items())
        raise ValueError(
            f"paper Table {table} has no column of {env_id} trained on {source!r} "
            f"demonstrations; its columns of {env_id}: {options}"
        )
    if column is None:
        covered = covered_tasks(table)
        families = ", ".join(dict.fromkeys(get_task(t).family for t in covered)) or "no"
        raise ValueError(
            f"paper Table {table} covers {families} tasks here, not {env_id}; it covers "
            f"{', '.join(covered) or 'none of the registered tasks'} (pass --env <one of them>)"
        )
    if column not in names:
        raise ValueError(
            f"task {env_id} is column {column!r} of paper Table {table}, which has none such; "
            f"its columns: {list(names)}"
        )
    return paper_column(table, column)


def default_env(table: str) -> str:
    """The task of a comparison of ``table`` without ``--env``.

    The registry's default task if the table covers it (or covers none), else the task of the
    table's first column that a registered task is (Table IV: Push Cup's).
    """
    covered = covered_tasks(table)
    if default_task_id() in covered or not covered:
        return default_task_id()
    for column in paper_columns(table):
        for env_id, columns in covered.items():
            if column in columns:
                return env_id
    return next(iter(covered))


def table_rows(table: str) -> tuple[str, ...]:
    """The variants of the paper's ``table``, in table order.

    Those the variant table lists under it, else those whose labels are its rows in the paper's
    data (Table IV: Table I's DP-C, KP-C, DP-T and KP-T).

    Raises:
        ValueError: An unknown table (the message lists the tables).
    """
    if any(table in v.paper_tables for v in VARIANTS.values()):
        return table_variants(table)
    names = {v.label: v.name for v in VARIANTS.values()}
    return tuple(names[label] for label in paper_table_rows(table) if label in names)


def _column_or_none(table: str, task: str, source: str) -> PaperColumn | None:
    """:func:`table_column`, or ``None`` for a task that is no column of it (or unregistered)."""
    if task not in registered_tasks():
        return None
    try:
        return table_column(table, task, source)
    except ValueError:
        return None


def paper_reference(
    task: str, methods: Sequence[str], table: str = "I", source: str = EXPERT_SOURCE
) -> dict[tuple[str, str], dict[str, float]]:
    """The paper's numbers of ``task``'s column of ``table``, keyed like protocol results.

    Values are in our units (:class:`~kan_policy.agents.evaluation.paper_tables.PaperColumn`);
    methods the paper lacks, and every method of a task that is no column of the table, get
    ``{}`` (shown as ``—``).
    """
    column = _column_or_none(table, task, source)
    rows = column.rows if column is not None else {}
    return {(task, m): dict(rows.get(m, {})) for m in methods}


def describe_paper_columns(
    table: str, columns: Mapping[str, PaperColumn | None], source: str = EXPERT_SOURCE
) -> str:
    """The note under the headline table: which of the paper's columns stand beside ours.

    Args:
        table: The paper's table.
        columns: Task -> its column of ``table`` (``None``: it is none).
        source: The demonstrations' source (it picks robomimic's ph or mh column).
    """
    found = [c for c in columns.values() if c is not None]
    missing = [task for task, c in columns.items() if c is None]
    absent = (
        f"{', '.join(missing)}: no column of paper Table {table} for {source!r} demonstrations "
        "(TaskSpec.paper_columns), shown as —."
    )
    if not found:
        return f"Paper columns: {absent}"
    titles = ", ".join(dict.fromkeys(c.title for c in found))
    notes = {c.title: _cur_note(c) for c in found}
    units = (
        next(iter(notes.values()))
        if len(set(notes.values())) == 1
        else "; ".join(f"{title}: {note}" for title, note in notes.items())
    )
    return (
        f"Paper columns: the KAN Policy paper's Table {table} ({titles}), as transcribed in "
        f"kan_policy/agents/evaluation/paper_tables.json ({units}). Compare with "
        "the paper on relative improvements only: absolute Cur and DSJ depend on units and "
        "conventions the paper does not state." + (f" {absent}" if missing else "")
    )


def _cur_note(column: PaperColumn) -> str:
    if column.cur_scale == 1:
        return "Cur as printed, in 1/m"
    return f"Cur in 1/m: the printed value x {column.cur_scale:g}"


# ----------------------------------------------------------------------------- report


def protocol_results(
    records: Sequence[EpisodeRecord], top_k: int
) -> dict[str, dict[tuple[str, str], ProtocolResult]]:
    """Selection rule -> :func:`evaluate_protocol` results (headline rule first)."""
    rules = [HEADLINE_RULE, *(r for r in SELECTION_RULES if r != HEADLINE_RULE)]
    return {rule: evaluate_protocol(records, rule, k=top_k) for rule in rules}


def best_checkpoint_records(
    records: Sequence[EpisodeRecord], variant: str, training_seed: int
) -> list[EpisodeRecord]:
    """Episodes of the highest-scoring checkpoint of one run (for the trajectory figure)."""
    of_run = [r for r in records if r.variant == variant and r.training_seed == training_seed]
    (best,) = select_checkpoints(summarise_checkpoints(of_run), "max")
    return sorted(
        (r for r in of_run if r.checkpoint_id == best.checkpoint_id), key=lambda r: r.seed
    )


def render_report(
    results_by_rule: Mapping[str, Mapping[tuple[str, str], ProtocolResult]],
    records: Sequence[EpisodeRecord],
    methods: Sequence[str],
    settings_lines: Sequence[str],
    top_k: int,
    table: str = "I",
    source: str = EXPERT_SOURCE,
) -> str:
    """``table.md``: the headline table with the paper block, then the other rules, then notes.

    The columns are :data:`TABLE_METRICS`, with the Succ-k columns of tasks that declare
    ``success_levels`` after success (in the tables and the bootstrap intervals). The paper block
    holds each task's column of ``table`` (``TaskSpec.paper_columns``; ``source``, the
    demonstrations' source, picks robomimic's ph or mh column) in our units, and the verdicts
    test the paper's claims on that column (Kitchen's: its Succ-5 claims; Table IV's: the
    real-world averages).
    """
    headline = results_by_rule[HEADLINE_RULE]
    tasks = sorted({task for task, _ in headline})
    metrics = with_level_metrics(TABLE_METRICS, tasks)
    present = set(methods)
    pairs = comparison_pairs([name for name, v in VARIANTS.items() if v.label in present])
    columns = {task: _column_or_none(table, task, source) for task in tasks}
    paper = {
        key: value
        for task in tasks
        for key, value in paper_reference(task, methods, table, source).items()
    }
    parts = [
        f"# {', '.join(tasks)}: the KAN Policy paper's Table {table} layout",
        "",
        *settings_lines,
        "",
        f"## Headline: {HEADLINE_RULE} selection",
        "",
        render_table_markdown(headline, methods=methods, pairs=pairs, metrics=metrics, paper=paper),
        describe_paper_columns(table, columns, source),
        "",
        "## Confidence intervals and the paper's claims (headline selection)",
        "",
    ]
    claim_groups: dict[str, list[str]] = {}  # headline_claims entry -> the tasks it is tested on
    for task, column in columns.items():
        key = TABLE_CLAIMS[table] if column is None else column.claims_key
        claim_groups.setdefault(key, []).append(task)
    for key, group in claim_groups.items():
        titles = [task if columns[task] is None else columns[task].title for task in group]
        parts += [
            render_intervals_markdown(
                [r for r in records if r.task in group],
                methods=methods,
                pairs=pairs,
                metrics=metrics,
                claims=paper_claims(key),
                claim_metrics=CLAIM_METRICS,
                k=top_k,
            ),
            f"The claims are the paper's {CLAIM_SCOPES[key]}; here they are tested on "
            f"{', '.join(dict.fromkeys(titles))} alone. Smoothness is read as the mean of the Cur "
            "and DSJ improvements.",
        ]
    ablation_columns = [c for t in tasks if (c := _column_or_none("III", t, source)) is not None]
    ablation = {
        m: v
        for m, v in (ablation_columns[0].rows if ablation_columns else {}).items()
        if m.replace(" ", "") in present
    }
    if table == "I" and any("+" in method for method in ablation):
        parts += [
            "",
            f"Paper Table III (module ablation, {ablation_columns[0].title} presumably):",
            "",
        ]
        parts += [
            f"- {method}: " + ", ".join(f"{k} {format_number(v)}" for k, v in values.items())
            for method, values in ablation.items()
        ]
    for rule, results in results_by_rule.items():
        if rule != HEADLINE_RULE:
            parts += [
                "",
                f"## {rule} selection",
                "",
                render_table_markdown(results, methods=methods, pairs=pairs, metrics=metrics),
            ]
    parts += ["", "## Selected checkpoints (headline)", ""]
    for (task, variant), result in sorted(headline.items()):
        chosen = "; ".join(
            f"seed {seed}: {', '.join(ids)}" for seed, ids in sorted(result.selected.items())
        )
        parts.append(f"- {task} {variant}: {chosen}")
    return "\n".join(parts) + "\n"


def protocol_json(
    results_by_rule: Mapping[str, Mapping[tuple[str, str], ProtocolResult]],
) -> dict:
    """JSON-ready ``rule -> "task|variant" -> metric -> {mean, std, unit, per_seed, n_nan}``."""

    def clean(value: float) -> float | None:
        return None if math.isnan(value) else value

    payload: dict = {}
    for rule, results in results_by_rule.items():
        payload[rule] = {}
        for (task, variant), result in results.items():
            payload[rule][f"{task}|{variant}"] = {
                "selected": {str(s): list(ids) for s, ids in result.selected.items()},
                "metrics": {
                    name: {
                        "mean": clean(stats.mean),
                        "std": clean(stats.std),
                        "unit": stats.unit,
                        "per_seed": {str(s): clean(v) for s, v in stats.per_seed.items()},
                        "n_nan": stats.n_nan,
                    }
                    for name, stats in result.metrics.items()
                },
            }
    return payload


def describe_demonstrations(cfg: DictConfig) -> str:
    """What the runs were trained on, read back from the dataset they used."""
    rows, metadata = make_demonstrations(cfg)
    episodes = int(torch.unique(rows["episode"]).numel())
    used = cfg.data.max_train_episodes or episodes
    return (
        f"{episodes} demonstrations ({rows.shape[0]} frames, source "
        f"{metadata.get('source', 'unknown')!r}) of which the first {used} train every run"
    )


def describe_sampling(cfg: DictConfig) -> str:
    """How one run's snapshots act: weights (EMA or raw) and, for diffusion, the sampler."""
    weights = "EMA weights" if cfg.train.ema_max_decay > 0 else "raw weights"
    family = get_variant(cfg.model.name).policy_type
    if family != "diffusion":
        return f"{variant_label(cfg.model.name)}: {family} sampling, {weights}"
    steps = f"{cfg.policy.num_inference_steps} {cfg.policy.sampler.upper()} steps"
    return f"{variant_label(cfg.model.name)}: {steps}, {weights}"


def describe_settings(
    plan: ComparisonPlan,
    configs: Mapping[tuple[str, int], DictConfig],
    clock: WallClock,
    demonstrations: str,
) -> list[str]:
    """Markdown lines stating data, budget, seeds, test protocol and wall time of the table."""
    cfg = next(iter(configs.values()))
    sampling = {describe_sampling(c) for c in configs.values()}
    return [
        f"- Task: {cfg.env}; data: {demonstrations}.",
        f"- Budget: {cfg.train.steps} steps, batch {cfg.train.batch_size}, preset "
        f"`{plan.preset}`, training seeds {', '.join(map(str, plan.seeds))}; "
        f"{plan.snapshots} snapshots per run (every {cfg.train.eval_interval} steps), "
        f"top-k k={plan.top_k}.",
        f"- Test: {plan.evaluation.episodes} episodes per snapshot, seeds "
        f"{plan.evaluation.start_seed}..{plan.evaluation.seeds[-1]}, cap "
        f"{plan.evaluation.max_steps} steps (dt {get_task(cfg.env).control_dt:g} s), "
        f"sampling seed 0; {'; '.join(sorted(sampling))}.",
        f"- Wall time: {clock.total / 60:.1f} min summed over sessions and parallel processes "
        f"(training and final evaluation {clock.training / 60:.1f} min, earlier snapshots "
        f"{clock.evaluation / 60:.1f} min; {clock.sessions} session(s)) on {plan.device} "
        f"({platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, torch threads: "
        f"{torch.get_num_threads()}).",
        f"- Overrides: {', '.join(plan.overrides) or 'none'}.",
    ]


def write_comparison(
    records: Sequence[EpisodeRecord],
    out: Path,
    *,
    methods: Sequence[str],
    top_k: int,
    settings_lines: Sequence[str] = (),
    plot_episodes: int = 4,
    table: str = "I",
    source: str = EXPERT_SOURCE,
) -> str:
    """Apply the protocol to all records and write the report files into ``out``.

    Args:
        records: Every episode of every evaluated snapshot of every run.
        out: Output folder.
        methods: Variant labels in table order (e.g. ``["DP-C", "KP-C", "DP-T", "KP-T"]``).
        top_k: ``k`` of the headline selection.
        settings_lines: Markdown lines describing data, budget, seeds and wall time.
        plot_episodes: Episodes drawn per variant in ``trajectories.png``.
        table: The paper's table whose layout and numbers the report follows.
        source: The demonstrations' source (``data.source``; picks robomimic's ph or mh column).

    Returns:
        The text of ``table.md``.
    """
    out.mkdir(parents=True, exist_ok=True)
    save_records_json(records, out / "results.json")
    save_records_csv(records, out / "results.csv")
    results_by_rule = protocol_results(records, top_k)
    text = render_report(results_by_rule, records, methods, settings_lines, top_k, table, source)
    (out / "table.md").write_text(text)
    (out / "protocol.json").write_text(json.dumps(protocol_json(results_by_rule), indent=2))
    first_seed = min(r.training_seed for r in records)
    figure_methods = [m for m in methods if any(r.variant == m for r in records)]
    write_trajectory_figure(
        {
            f"{m} (seed {first_seed}, best)": best_checkpoint_records(records, m, first_seed)
            for m in figure_methods
        },
        out / "trajectories.png",
        get_task(records[0].task),
        plot_episodes,
    )
    write_protocol_bars(results_by_rule[HEADLINE_RULE], out / "metrics.png")
    return text


# ----------------------------------------------------------------------------- CLI


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    parser = argparse.ArgumentParser(
        prog="kan-policy compare",
        description="Train and compare the rows of one of the paper's tables (default: Table I).",
    )
    parser.add_argument(
        "--table",
        choices=PAPER_TABLES,
        default="I",
        help="the paper's table to reproduce: I (DP-C, KP-C, DP-T, KP-T on the simulation tasks), "
        "II (Group-KAN on BET, IBC and DP-C), III (module ablation), IV (Table I's rows on the "
        "real-world RM65 tasks); default: I",
    )
    parser.add_argument(
        "--env",
        default=None,
        metavar="ID",
        help="registered task to run on, a column of --table (default: the registry's default "
        "task if it is one, else the task of the table's first column)",
    )
    parser.add_argument(
        "--variants",
        nargs="+",
        choices=list(VARIANTS),
        default=None,
        help="variants to train (default: the rows of --table)",
    )
    parser.add_argument(
        "--seeds",
        nargs="+",
        type=non_negative_int,
        default=[0, 1, 2],
        help="training seeds (default: 0 1 2)",
    )
    parser.add_argument(
        "--steps",
        type=positive_int,
        default=None,
        help="optimisation steps per run (default: the recipes' train.steps)",
    )
    parser.add_argument(
        "--preset", choices=PRESET_NAMES, default="cpu", help="model size preset (default: cpu)"
    )
    parser.add_argument(
        "--snapshots",
        type=positive_int,
        default=3,
        help="snapshots evaluated per run, the last included (default: 3)",
    )
    parser.add_argument(
        "--top-k",
        type=positive_int,
        default=5,
        help="k of the headline top-k selection (default: 5)",
    )
    add_rollout_arguments(parser)
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("outputs/compare"),
        help="output folder (default: outputs/compare)",
    )
    parser.add_argument(
        "--override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra Hydra override for every run (repeatable)",
    )
    add_runtime_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Train, evaluate and report; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    set_threads(args.threads)
    env_overrides = [o for o in args.override if o.partition("=")[0].lstrip("+") == "env"]
    if args.env is not None and env_overrides:
        parser.error(f"name the task once: --env {args.env} or --override {env_overrides[0]}")
    try:
        plan = ComparisonPlan(
            variants=tuple(args.variants or table_rows(args.table)),
            seeds=tuple(args.seeds),
            steps=args.steps,
            preset=args.preset,
            snapshots=args.snapshots,
            top_k=args.top_k,
            evaluation=EvaluationSettings(
                start_seed=args.start_seed,
                episodes=args.episodes,
                num_envs=args.num_envs,
                max_steps=args.max_steps,
            ),
            out=args.out,
            device=args.device,
            threads=args.threads,
            overrides=tuple(args.override),
            env=args.env or ("" if env_overrides else default_env(args.table)),
        )
        configs = {
            (variant, seed): compose_run_config(plan, variant, seed)
            for variant in plan.variants
            for seed in plan.seeds
        }
        tasks = {cfg.env for cfg in configs.values()}
        sources = {cfg.data.source for cfg in configs.values()}
        if len(tasks) != 1 or len(sources) != 1:
            raise ValueError(
                "the runs of a comparison must share one env and one data.source, got "
                f"{sorted(tasks)} and {sorted(sources)}"
            )
        source = sources.pop()
        table_column(args.table, next(iter(tasks)), source)  # before any training
        plan = dataclasses.replace(plan, evaluation=plan.evaluation.resolved(get_task(tasks.pop())))
    except (ValueError, HydraException, OmegaConfBaseException) as error:
        parser.error(str(error))
    if args.no_progress:
        for cfg in configs.values():
            cfg.train.progress_bar = False

    clock_path = plan.out / WALL_TIME_FILE
    try:
        WallClock.load(clock_path)  # a corrupt file stops the run before any work
    except ValueError as error:
        parser.error(str(error))
    session = WallClock(sessions=1)
    try:
        records = train_and_evaluate(plan, configs, clock=session, progress=not args.no_progress)
    except (KeyboardInterrupt, TrainingInterruptedError):
        print(
            f"\ninterrupted: finished work is kept under {plan.out}; rerun the same command to "
            "resume",
            file=sys.stderr,
        )
        return 130
    finally:
        clock = session.add_to(clock_path)
    first = next(iter(configs.values()))
    settings_lines = describe_settings(plan, configs, clock, describe_demonstrations(first))
    methods = [variant_label(v) for v in plan.variants]
    text = write_comparison(
        records,
        plan.out,
        methods=methods,
        top_k=plan.top_k,
        settings_lines=settings_lines,
        table=args.table,
        source=source,
    )
    print(text)
    print(f"wrote {plan.out}/table.md, results.json, protocol.json, trajectories.png, metrics.png")
    print(f"wall time: {clock.total:.0f} s over {clock.sessions} session(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
