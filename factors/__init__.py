"""Measurement models and GTSAM factors of a single-axis rotating north-finder.

See ``../shared/conventions.md`` (mirrored in README) for frames, signs and units.
"""
