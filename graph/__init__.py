"""Building and solving north-finder graphs: batch, sliding window, calibration, and the CLI."""
