"""Truth simulator of a single-axis rotating north-finder (independent of the estimator's model)."""
