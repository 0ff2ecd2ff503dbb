"""Collect scripted-expert demonstrations into a ``kp:`` dataset (``kan-policy collect``).

Example:
    python recipes/collect_demos.py --env KP/PushT-v0 --episodes 200 --seed 0 --workers 2

Attempt ``k`` resets the env with seed ``seed * 1_000_000 + k``; the dataset holds the first
``--episodes`` successful attempts, so it is identical for any ``--workers``. Ctrl-C keeps every
finished episode in ``<out>/<name>.staging``; rerunning the same command resumes from there.
"""

from __future__ import annotations

import sys

from kan_policy.agents.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["collect", *sys.argv[1:]]))
