"""Realism metrics, the batched rollout evaluator, fitting and the paper's evaluation report."""
