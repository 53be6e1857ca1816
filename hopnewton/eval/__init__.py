"""Evaluation: its settings, the policies and baselines, rollouts, metrics, figures, the command grid, comparisons,
videos, live play and the USD writers."""
