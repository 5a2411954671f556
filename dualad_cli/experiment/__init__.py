"""Experiments: configuration, the job runner, hard-set selection, score tables."""
