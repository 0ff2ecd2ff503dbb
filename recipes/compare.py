"""``kan-policy compare``: see :mod:`kan_policy.agents.evaluation.comparison`."""

from kan_policy.agents.evaluation.comparison import main

if __name__ == "__main__":
    raise SystemExit(main())
