"""``kan-policy evaluate``: see :mod:`kan_policy.agents.evaluation.evaluate_command`."""

from kan_policy.agents.evaluation.evaluate_command import main

if __name__ == "__main__":
    raise SystemExit(main())
