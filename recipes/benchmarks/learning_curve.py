"""Learning curves: success and score against training step and training time, per variant.

Each variant trains once with its recipe config (``kan-policy train``; resumable) and writes
``--snapshots`` evenly spaced EMA snapshots; every snapshot is evaluated on the validation seeds
(``eval.validation_start_seed``, never the test seeds: the curve may be used to choose a budget),
and the recipe itself tests the final one on the task's test seeds. Writes to ``--out``:
``learning_curve.csv`` (one row per variant and snapshot: step, training seconds from the
snapshot's clock, success, score), ``learning_curve.png`` and ``runs/<variant>/seed<seed>/`` (the
runs and their evaluations; the layout of ``kan-policy compare``, so ``--out`` of a comparison
draws the curves of its runs without training them again). Rerunning the same command resumes
training and evaluation. ``--label`` names a set of settings in the CSV and plot (e.g. Diffusion
Policy's own settings); ``--also`` adds the rows of earlier CSVs to the plot.

    python recipes/benchmarks/learning_curve.py --variants kp_c dp_c --snapshots 5
    python recipes/benchmarks/learning_curve.py --variants dp_c --label "DP settings" \
        --out outputs/curve_dp --override policy.prediction_type=epsilon --override optim.lr=1e-4 \
        --also outputs/learning_curve/learning_curve.csv
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from kan_policy.agents.evaluation.comparison import final_records_path, run_folder
from kan_policy.agents.evaluation.snapshot_evaluation import (
    EvaluationSettings,
    ResultsFolder,
    evaluate_snapshot,
    load_snapshot,
    set_threads,
)
from kan_policy.agents.policy_checkpoint import read_snapshot_metadata
from kan_policy.agents.training.config_schema import EvalConfig
from kan_policy.agents.training.hydra_entry import compose_config, train
from kan_policy.agents.variants import VARIANTS, variant_label
from kan_policy.envs.task_registry import get_task

FIELDS = ("variant", "step", "train_minutes", "success", "score", "episodes", "seeds")


def train_with_snapshots(variant: str, args: argparse.Namespace) -> Path:
    """Train (or resume) ``variant``; returns its run folder."""
    run_dir = run_folder(args.out, variant, args.seed)
    cfg = compose_config(
        variant,
        [
            f"run_dir={run_dir}",
            f"seed={args.seed}",
            f"threads={args.threads}",
            "eval.during_training_episodes=0",
            *(["train.progress_bar=false"] if args.no_progress else []),
            *args.override,
        ],
    )
    cfg.train.eval_interval = -(-cfg.train.steps // args.snapshots)  # ceil: the last is "last"
    if not final_records_path(run_dir).exists():  # else trained and tested already
        train(cfg)
    return run_dir


def curve_rows(variant: str, run_dir: Path, args: argparse.Namespace) -> list[dict]:
    """Evaluate every snapshot of the run on the validation seeds; one row per snapshot."""
    folder = ResultsFolder(run_dir / "validation")
    rows = []
    for path in sorted((run_dir / "snapshots").glob("step_*.ckpt")):
        snapshot = load_snapshot(path)
        task = get_task(snapshot.env_id)
        settings = EvaluationSettings(
            start_seed=args.validation_start_seed,
            episodes=args.episodes,
            num_envs=min(args.num_envs, args.episodes),
            max_steps=task.max_episode_steps,
        )
        records, _ = evaluate_snapshot(snapshot, folder, settings, progress=not args.no_progress)
        seconds = load_snapshot_seconds(path)
        rows.append(
            {
                "variant": variant_label(variant) + (f" ({args.label})" if args.label else ""),
                "step": snapshot.labels.checkpoint_step,
                "train_minutes": round(seconds / 60, 2) if seconds is not None else "",
                "success": sum(r.success for r in records) / len(records),
                "score": round(sum(r.score for r in records) / len(records), 4),
                "episodes": len(records),
                "seeds": f"{settings.seeds[0]}-{settings.seeds[-1]}",
            }
        )
    return rows


def load_snapshot_seconds(path: Path) -> float | None:
    """The snapshot's training clock (``info.train_seconds``), if it has one."""
    seconds = read_snapshot_metadata(path).get("info", {}).get("train_seconds")
    return None if seconds is None else float(seconds)


def read_rows(path: Path) -> list[dict]:
    """The rows of a ``learning_curve.csv`` with numeric step, success and score."""
    with path.open(newline="") as file:
        return [
            {
                **row,
                "step": int(row["step"]),
                "success": float(row["success"]),
                "score": float(row["score"]),
            }
            for row in csv.DictReader(file)
        ]


def plot(rows: list[dict], path: Path) -> None:
    """Success and score against step, one line per variant."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for label in dict.fromkeys(r["variant"] for r in rows):
        points = sorted(
            (r["step"], r["success"], r["score"]) for r in rows if r["variant"] == label
        )
        steps = [p[0] for p in points]
        axes[0].plot(steps, [100 * p[1] for p in points], "-o", label=label)
        axes[1].plot(steps, [p[2] for p in points], "-o", label=label)
    axes[0].set(xlabel="training step", ylabel="success [%]", title="validation seeds")
    axes[1].set(xlabel="training step", ylabel="score", title="validation seeds")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=["kp_c", "dp_c"])
    parser.add_argument("--snapshots", type=int, default=4, help="evaluated snapshots per run")
    parser.add_argument("--episodes", type=int, default=50, help="validation episodes")
    parser.add_argument(
        "--validation-start-seed", type=int, default=EvalConfig().validation_start_seed
    )
    parser.add_argument("--num-envs", type=int, default=25)
    parser.add_argument("--seed", type=int, default=0, help="training seed")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    parser.add_argument("--out", type=Path, default=Path("outputs/learning_curve"))
    parser.add_argument(
        "--override", action="append", default=[], help="Hydra override for every variant"
    )
    parser.add_argument("--label", default="", help="name of these settings in the CSV and plot")
    parser.add_argument(
        "--also", nargs="+", type=Path, default=[], help="earlier learning_curve.csv files to plot"
    )
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args()
    for name in ("snapshots", "episodes", "num_envs"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    set_threads(args.threads)
    rows = []
    for variant in args.variants:
        rows += curve_rows(variant, train_with_snapshots(variant, args), args)
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "learning_curve.csv").open("w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    plot(
        rows + [row for path in args.also for row in read_rows(path)],
        args.out / "learning_curve.png",
    )
    for row in rows:
        print(row)
    print(f"wrote {args.out / 'learning_curve.csv'} and {args.out / 'learning_curve.png'}")


if __name__ == "__main__":
    main()
