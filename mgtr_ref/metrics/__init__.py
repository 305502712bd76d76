"""The Waymo motion metrics, re-derived in NumPy and checked against the official op.

    from mgtr_ref.metrics import compute_motion_metrics, check_inputs
    result = compute_motion_metrics(check_inputs(arrays))
    print(result.table())

``evaluate_predictions`` scores the project's own predictions (``mgtr_ref.predictions``) on
scenarios. The specification is ``book/womd_metrics.md``; "spec N" in the docstrings of
this package names its sections.

Taught in notebook 10 (``notebooks/10_metrics.ipynb``).
"""
from mgtr_ref.metrics.config import CHALLENGE, METRICS, MetricsConfig, TrajectoryType
from mgtr_ref.metrics.inputs import (MetricsInputError, MetricsInputs, check_inputs,
                                     load_inputs)
from mgtr_ref.metrics.motion_metrics import compute_motion_metrics
from mgtr_ref.metrics.result import MotionMetrics
from mgtr_ref.metrics.trajectory_types import classify_trajectories

__all__ = ["CHALLENGE", "METRICS", "MetricsConfig", "TrajectoryType", "MetricsInputError",
           "MetricsInputs", "check_inputs", "load_inputs", "compute_motion_metrics",
           "MotionMetrics", "classify_trajectories"]
