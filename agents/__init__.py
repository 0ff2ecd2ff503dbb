"""kan_policy.agents."""
