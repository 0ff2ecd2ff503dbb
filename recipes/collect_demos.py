"""Collect scripted-expert demonstrations into a ``kp:`` dataset (thin CLI over demo_collection).

Example:
    python recipes/collect_demos.py --env KP/PushT-v0 --episodes 200 --seed 0 --workers 2

Attempt ``k`` resets the env with seed ``seed * 1_000_000 + k``; the dataset holds the first
``--episodes`` successful attempts, so it is identical for any ``--workers``. Ctrl-C keeps every
finished episode in ``<out>/<name>.staging``; rerunning the same command resumes from there.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import kan_policy.envs  # noqa: F401  (registers the KP/* env ids)
from kan_policy.envs.dataset_catalog import dataset_name, default_dataset_root
from kan_policy.envs.demo_collection import STAGING_SUFFIX, collect_demos


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="KP/PushT-v0", help="env id, e.g. KP/PushT-v0")
    parser.add_argument("--episodes", type=int, default=200, help="successful episodes wanted")
    parser.add_argument("--seed", type=int, default=0, help="collection seed (>= 0)")
    parser.add_argument("--out", default=None, help="dataset root (default: project data root)")
    parser.add_argument("--name", default=None, help="dataset name (default: per env id)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    parser.add_argument(
        "--overwrite", action="store_true", help="discard data collected with other settings"
    )
    args = parser.parse_args()
    root = args.out if args.out is not None else default_dataset_root()
    name = args.name if args.name is not None else dataset_name(args.env, "expert")
    start = time.perf_counter()
    try:
        path = collect_demos(
            args.env,
            args.episodes,
            seed=args.seed,
            root=root,
            name=name,
            workers=args.workers,
            overwrite=args.overwrite,
        )
    except ValueError as error:  # bad arguments or settings, found before any episode runs
        parser.error(str(error))
    except KeyboardInterrupt:
        staging = Path(root) / f"{name}{STAGING_SUFFIX}"
        kept = len(list(staging.glob("attempt_*.npz"))) if staging.is_dir() else 0
        print(
            f"\nstopped: {kept} finished episode attempts kept in {staging}; rerun the same "
            "command to resume",
            file=sys.stderr,
        )
        sys.exit(130)
    minutes = (time.perf_counter() - start) / 60
    print(f"wrote {path} in {minutes:.1f} min")
    print(f"load it with load_dataset('kp:{name}', root={str(root)!r})")


if __name__ == "__main__":
    main()
