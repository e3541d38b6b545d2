"""Truth simulator of a single-axis rotating north-finder (independent of the estimator's model)."""

from .imu_model import ImuErrors
from .profiles import (Profile, concat, constant_rate, custom_table, dwell, indexed, oscillate,
                       rate_ramp, reciprocate, with_vibration)
from .scenario import EncoderModel, Scenario
from .simulator import Chunk, instantaneous_truth, simulate, simulate_chunks

__all__ = [
    "ImuErrors", "Profile", "concat", "constant_rate", "custom_table", "dwell", "indexed",
    "oscillate", "rate_ramp", "reciprocate", "with_vibration", "EncoderModel", "Scenario", "Chunk",
    "instantaneous_truth", "simulate", "simulate_chunks",
]
