"""Baselines and benchmarks that the factor-graph estimator is measured against."""
