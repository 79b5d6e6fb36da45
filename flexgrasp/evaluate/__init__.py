"""Evaluation: metrics of priors and results, and their reports."""
