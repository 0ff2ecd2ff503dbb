"""Evaluation: trajectory metrics, the paper protocol, runners and reports."""
