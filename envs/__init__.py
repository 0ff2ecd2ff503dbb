"""kan_policy.envs."""
