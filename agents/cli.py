"""The ``kan-policy`` command: collect and export demonstrations, train, evaluate and compare.

Installed as a console script with the package, so it works from any directory without the
repository's ``recipes/`` folder (which holds thin scripts over the same functions)::

    kan-policy collect --env KP/PushT-v0 --episodes 200 --seed 0 --workers 2
    kan-policy collect --env KP/Can-v0 --source mh               # another scripted source
    kan-policy export --env KP/Can-v0 --out can_ph.hdf5          # robomimic HDF5
    kan-policy train kp_c env=KP/PushT-v0 train.steps=2000      # Hydra overrides, validated
    kan-policy evaluate outputs/kp_c/KP_PushT-v0/seed0 --episodes 50
    kan-policy compare --seeds 0 1 2 --preset cpu
    kan-policy compare --table IV --env KP/RM65Give-v0 --seeds 0 1 2   # a paper table's column
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from hydra.errors import HydraException
from omegaconf.errors import OmegaConfBaseException

from kan_policy.agents.variants import VARIANTS
from kan_policy.envs import default_task_id, registered_tasks
from kan_policy.envs.dataset_catalog import EXPERT_SOURCE, dataset_name, default_dataset_root
from kan_policy.envs.dataset_export import export_dataset
from kan_policy.envs.demo_collection import STAGING_SUFFIX, collect_demos


def add_collect_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``kan-policy collect``."""
    parser.add_argument(
        "--env",
        default=default_task_id(),
        choices=registered_tasks(),
        help=f"registered task (default: {default_task_id()})",
    )
    parser.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="successful episodes wanted (default: the recipes' data.episodes for the task "
        "and source)",
    )
    parser.add_argument("--seed", type=int, default=0, help="collection seed (>= 0)")
    parser.add_argument(
        "--source",
        default=EXPERT_SOURCE,
        help=f"scripted source: {EXPERT_SOURCE} (default) or another of the task's, e.g. mh",
    )
    parser.add_argument("--out", default=None, help="dataset root (default: project data root)")
    parser.add_argument("--name", default=None, help="dataset name (default: per env id)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    parser.add_argument(
        "--overwrite", action="store_true", help="discard data collected with other settings"
    )


def run_collect(args: argparse.Namespace) -> int:
    """Collect scripted-expert demonstrations (resumable: rerun the same command)."""
    root = args.out if args.out is not None else default_dataset_root()
    name = args.name if args.name is not None else dataset_name(args.env, args.source)
    from kan_policy.agents.training.config_schema import task_demo_count

    episodes = args.episodes
    if episodes is None:
        episodes = task_demo_count(args.env, args.source)
    start = time.perf_counter()
    try:
        path = collect_demos(
            args.env,
            episodes,
            seed=args.seed,
            source=args.source,
            root=root,
            name=name,
            workers=args.workers,
            overwrite=args.overwrite,
        )
    except KeyboardInterrupt:
        staging = Path(root) / f"{name}{STAGING_SUFFIX}"
        kept = len(list(staging.glob("attempt_*.npz"))) if staging.is_dir() else 0
        print(
            f"\nstopped: {kept} finished episode attempts kept in {staging}; rerun the same "
            "command to resume",
            file=sys.stderr,
        )
        return 130
    print(f"wrote {path} in {(time.perf_counter() - start) / 60:.1f} min")
    print(f"load it with load_dataset('kp:{name}', root={str(root)!r})")
    return 0


def add_export_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``kan-policy export``."""
    parser.add_argument("--env", required=True, choices=registered_tasks(), help="registered task")
    parser.add_argument("--out", required=True, type=Path, help="file to write")
    parser.add_argument(
        "--format", default=None, help="public format (default: the task's only exporter)"
    )
    parser.add_argument(
        "--source", default=EXPERT_SOURCE, help=f"dataset source (default: {EXPERT_SOURCE})"
    )
    parser.add_argument("--root", default=None, help="dataset root (default: project data root)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")


def run_export(args: argparse.Namespace) -> int:
    """Write a collected or imported dataset in a public format (e.g. robomimic HDF5)."""
    start = time.perf_counter()
    path = export_dataset(
        args.env,
        args.out,
        file_format=args.format,
        source=args.source,
        root=args.root,
        overwrite=args.overwrite,
    )
    print(f"wrote {path} in {time.perf_counter() - start:.1f} s")
    return 0


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``kan-policy train``."""
    parser.add_argument("variant", choices=list(VARIANTS), help="the variant to train")
    parser.add_argument(
        "overrides", nargs="*", metavar="KEY=VALUE", help="Hydra overrides, e.g. train.steps=200"
    )


def run_train(args: argparse.Namespace) -> int:
    """Train (and test) one variant offline; rerunning the same command resumes."""
    from kan_policy.agents.training.hydra_entry import compose_config, train

    train(compose_config(args.variant, args.overrides))
    return 0


def _add_forwarded_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("arguments", nargs=argparse.REMAINDER, help="see --help of the command")


def run_evaluate(args: argparse.Namespace) -> int:
    """Evaluate policy snapshots into a report folder."""
    from kan_policy.agents.evaluation.evaluate_command import main as evaluate_main

    return evaluate_main(args.arguments)


def run_compare(args: argparse.Namespace) -> int:
    """Train and compare variants under the paper's protocol."""
    from kan_policy.agents.evaluation.comparison import main as compare_main

    return compare_main(args.arguments)


# Commands whose options are their own parser's (``kan-policy evaluate --help``).
_FORWARDED = ("evaluate", "compare")
_SUBCOMMANDS: dict[str, tuple[str, Callable, Callable]] = {
    "collect": (
        "collect scripted-expert demonstrations into a kp: dataset",
        add_collect_arguments,
        run_collect,
    ),
    "export": (
        "write a dataset in a public format (robomimic HDF5)",
        add_export_arguments,
        run_export,
    ),
    "train": ("train one variant offline and test it", add_train_arguments, run_train),
    "evaluate": (
        "evaluate policy snapshots on the test seeds",
        _add_forwarded_arguments,
        run_evaluate,
    ),
    "compare": (
        "train and compare the rows of one of the paper's tables (paper protocol)",
        _add_forwarded_arguments,
        run_compare,
    ),
}


def build_parser() -> argparse.ArgumentParser:
    """The ``kan-policy`` parser with one subparser per subcommand."""
    parser = argparse.ArgumentParser(prog="kan-policy", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True)
    for name, (help_text, add_arguments, _) in _SUBCOMMANDS.items():
        add_arguments(subparsers.add_parser(name, help=help_text, description=help_text))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``kan-policy`` console script; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in _FORWARDED:  # their own parsers answer --help and report errors
        return _SUBCOMMANDS[argv[0]][2](argparse.Namespace(arguments=argv[1:]))
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return _SUBCOMMANDS[args.command][2](args)
    # Bad input (a misspelled override, an unregistered env...): the message says what and
    # which choices exist.
    except (ValueError, HydraException, OmegaConfBaseException) as error:
        parser.error(str(error))
    return 2  # unreachable: parser.error exits


if __name__ == "__main__":
    raise SystemExit(main())
