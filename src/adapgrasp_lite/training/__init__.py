"""Training, evaluation, results files and the shared run artifacts (datasets, checkpoints)."""
