"""Evaluation: closed-loop rollouts, offline metrics, ablations and reports."""
