"""KP vs DP on one training seed each: every metric with its 95 % bootstrap interval over episodes.

``python recipes/benchmarks/pair_intervals.py outputs/dp_c/KP_Can-v0/seed0/eval/results.json
outputs/kp_c/KP_Can-v0/seed0/eval/results.json`` (baseline first) prints, per metric, both runs'
intervals and the relative improvement of the second over the first (positive = better), from
the recipes' per-episode records. Episodes are resampled, training seeds are not (there is one),
so the intervals leave out training-seed variance: ``kan-policy compare --seeds 0 1 2`` is the
paper's protocol. A records file may also be a CSV (``results.csv``, or the per-episode files
committed under ``recipes/results/``); one that holds several variants or tasks needs
``--variants BASELINE CANDIDATE`` (e.g. ``DP-T KP-T``) and ``--task ID`` to pick the runs (the same
file may then be given twice). The two runs may also be one variant on two tasks, e.g. delta vs
absolute actions (``KP/Can-v0`` vs ``KP/CanAbs-v0``): they are then labelled by task.
"""

from __future__ import annotations

import argparse

from kan_policy.agents.evaluation.bootstrap import (
    bootstrap_distributions,
    percentile_interval,
    relative_improvement_draws,
)
from kan_policy.agents.evaluation.protocol import metric_spec, with_level_metrics
from kan_policy.agents.evaluation.records import EpisodeRecord, load_records_csv, load_records_json

DEFAULT_METRICS = ("success", "score", "execution_time", "curvature", "curvature_gated", "dsj")


def load_run(path: str, variant: str | None, task: str | None) -> list[EpisodeRecord]:
    """The records of one run in a JSON or CSV records file, picked by variant and task.

    Raises:
        ValueError: No record matches, or the file holds several runs and nothing picks one.
    """
    records = load_records_csv(path) if path.endswith(".csv") else load_records_json(path)
    picked = [
        r
        for r in records
        if (variant is None or r.variant == variant) and (task is None or r.task == task)
    ]
    runs = sorted({(r.task, r.variant, r.training_seed, r.checkpoint_id) for r in picked})
    if not runs:
        raise ValueError(f"{path}: no records of variant {variant!r} on task {task!r}")
    if len(runs) > 1:
        raise ValueError(
            f"{path}: holds {len(runs)} runs (task, variant, seed, checkpoint) {runs}: pick "
            "one with --variants and --task"
        )
    return picked


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("baseline", help="records file of the baseline run (e.g. DP-C)")
    parser.add_argument("candidate", help="records file of the compared run (e.g. KP-C)")
    parser.add_argument(
        "--variants", nargs=2, metavar=("BASELINE", "CANDIDATE"), help="variant labels to pick"
    )
    parser.add_argument("--task", help="task id to pick (files holding several tasks)")
    parser.add_argument(
        "--metrics",
        nargs="+",
        help="metric names, or succ_<k> (default: the main ones and the task's Succ-k levels)",
    )
    args = parser.parse_args()

    variants = args.variants or (None, None)
    try:
        runs = [
            load_run(path, variant, args.task)
            for path, variant in zip((args.baseline, args.candidate), variants, strict=True)
        ]
    except (OSError, ValueError) as err:
        parser.error(str(err))
    keys = [(r[0].task, r[0].variant) for r in runs]
    same_task, same_variant = (keys[0][i] == keys[1][i] for i in (0, 1))
    if same_task == same_variant:
        parser.error(f"need two variants of one task or one variant on two tasks, got {keys}")
    # What differs names the runs; what they share heads the report.
    shared, labels = (
        (keys[0][0], [k[1] for k in keys]) if same_task else (keys[0][1], [k[0] for k in keys])
    )
    if args.metrics is None:
        args.metrics = list(with_level_metrics(DEFAULT_METRICS, sorted({k[0] for k in keys})))
    for metric in args.metrics:
        try:
            metric_spec(metric)
        except ValueError as err:
            parser.error(str(err))
    draws = bootstrap_distributions(runs[0] + runs[1], metrics=args.metrics, rule="last", k=1)
    base, cand = (draws[key] for key in keys)
    print(f"{shared}: {labels[1]} vs {labels[0]}, 95 % intervals over episodes")
    for metric in args.metrics:
        ri = relative_improvement_draws(
            cand[metric], base[metric], higher_is_better=metric_spec(metric).higher_is_better
        )
        b, c, r = (percentile_interval(d) for d in (base[metric], cand[metric], ri))
        print(
            f"{metric}: {labels[0]} [{b.low:.4g}, {b.high:.4g}]  {labels[1]} [{c.low:.4g}, "
            f"{c.high:.4g}]  RI [{r.low:+.1f}, {r.high:+.1f}] %"
        )


if __name__ == "__main__":
    main()
