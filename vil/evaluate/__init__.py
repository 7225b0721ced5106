"""Evaluation: rollouts from fixed seeds under any viewpoint, metrics."""
