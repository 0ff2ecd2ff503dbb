"""kan_policy.modules."""
