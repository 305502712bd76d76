"""The Waymo motion-challenge metrics configuration, and the names of its breakdowns.

The paper reports minADE, minFDE, miss rate and mAP "on the WOMD-LiDAR val set" (Sec. IV,
Tables I-III), i.e. with the official Waymo evaluator under its challenge configuration
(``GetChallengeConfig`` of ``metrics/motion_metrics.cc``; every value is restated in
``book/womd_metrics.md``, section 1). All float fields of that config are
protobuf ``float``: we keep their float32 values, widened to double, as the evaluator does.

Index conventions (10 Hz ground truth, 2 Hz predictions)::

    ratio = track_steps_per_second / prediction_steps_per_second = 5
    track index of prediction step p:  ts(p) = (p + 1) * 5 + 10      p = 0..15 -> 15, 20, ..., 90

Deviations from the paper: none (the paper uses the official evaluator).
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np


def _f32(value: float) -> float:
    """A Python float holding the float32 value of ``value`` (how the C++ op sees the config)."""
    return float(np.float32(value))


@dataclass(frozen=True)
class MetricsConfig:
    """The challenge configuration of the WOMD motion metrics (spec section 1)."""

    track_steps_per_second: int = 10       # ground truth rate (Hz)
    prediction_steps_per_second: int = 2   # rate the evaluator scores predictions at (Hz)
    track_history_samples: int = 10        # index of the current step in the 91-step track
    track_future_samples: int = 80         # 8 s of future at 10 Hz
    speed_lower_bound: float = _f32(1.4)   # m/s; below it the miss box is scaled by 0.5
    speed_upper_bound: float = _f32(11.0)  # m/s; above it the miss box has its full size
    speed_scale_lower: float = _f32(0.5)
    speed_scale_upper: float = _f32(1.0)
    measurement_steps: tuple[int, ...] = (5, 9, 15)  # 2 Hz indices of the 3, 5 and 8 s horizons
    lateral_miss_thresholds: tuple[float, ...] = (_f32(1.0), _f32(1.8), _f32(3.0))       # m
    longitudinal_miss_thresholds: tuple[float, ...] = (_f32(2.0), _f32(3.6), _f32(6.0))  # m
    max_predictions: int = 6               # only the first 6 predictions (by index) are scored

    @property
    def ratio(self) -> int:
        """10 Hz track steps per 2 Hz prediction step (5)."""
        return self.track_steps_per_second // self.prediction_steps_per_second

    @property
    def num_prediction_steps(self) -> int:
        """Prediction steps the evaluator requires (16)."""
        return self.track_future_samples // self.ratio

    @property
    def num_track_steps(self) -> int:
        """Ground-truth states every track must have (91)."""
        return self.track_history_samples + self.track_future_samples + 1

    def track_indices(self) -> np.ndarray:
        """(16,) the 10 Hz track index ``ts(p)`` of each 2 Hz prediction step."""
        p = np.arange(self.num_prediction_steps)
        return (p + 1) * self.ratio + self.track_history_samples

    def horizons_seconds(self) -> tuple[int, ...]:
        """(3, 5, 8): the horizon of each measurement step, ``(step + 1) / 2`` seconds."""
        return tuple((s + 1) // self.prediction_steps_per_second for s in self.measurement_steps)


CHALLENGE = MetricsConfig()

# The object types the evaluator reports, in its output order (WOMD ObjectType values).
REPORTED_TYPES = {"VEHICLE": 1, "PEDESTRIAN": 2, "CYCLIST": 3}
# Metrics in the official op's output order, then soft mAP (which the op does not output).
OFFICIAL_METRICS = ("minADE", "minFDE", "MissRate", "OverlapRate", "mAP")
METRICS = OFFICIAL_METRICS + ("SoftmAP",)
# Priority of an object type when a joint prediction mixes types (indexed by ObjectType value:
# UNSET 0, VEHICLE 1, PEDESTRIAN 2, CYCLIST 3, OTHER 4): UNSET < OTHER < VEHICLE < PED < CYC.
TYPE_PRIORITY = np.array([0, 2, 3, 4, 1])


class TrajectoryType(IntEnum):
    """The evaluator's motion buckets for mAP (``motion_metrics_utils.h``)."""

    STATIONARY = 0
    STRAIGHT = 1
    STRAIGHT_LEFT = 2
    STRAIGHT_RIGHT = 3
    LEFT_U_TURN = 4
    LEFT_TURN = 5
    RIGHT_U_TURN = 6
    RIGHT_TURN = 7


NUM_TRAJECTORY_TYPES = 8


def breakdown_names(config: MetricsConfig = CHALLENGE) -> list[str]:
    """['TYPE_VEHICLE_5', 'TYPE_VEHICLE_9', ..., 'TYPE_CYCLIST_15']: the op's 9 output slots."""
    return [f"TYPE_{t}_{s}" for t in REPORTED_TYPES for s in config.measurement_steps]
