"""Which way did the ground truth go? The evaluator's trajectory-type classifier (for mAP).

mAP is not one precision-recall curve: the evaluator first sorts every ground-truth track into
one of eight motion buckets (stationary, straight, straight-left, straight-right, left turn,
right turn, left U-turn, right U-turn), computes one average precision per bucket and averages
the buckets that have samples. Rare manoeuvres therefore weigh as much as common ones.

The rules (``ClassifyTrack`` of ``motion_metrics_utils.cc``, the 2024 version that the current
evaluator uses; spec section 5.1), with ``start`` the current state (index 10) and ``end`` the
last valid state among indices 11..90::

    Δ = end.xy - start.xy,   (dx, dy) = R(-start.heading) Δ     displacement in the start frame
    heading_diff = wrap(end.heading - start.heading)             in [-π, π)
    max_speed = max(|start.v|, |end.v|)
    1. max_speed < 2.0 and |Δ| < 3.0               -> STATIONARY
    2. |heading_diff| < π/6:  |dy| < 2.5 -> STRAIGHT, dy < 0 -> STRAIGHT_RIGHT, else STRAIGHT_LEFT
    3. dy < 0:  dx < 0 -> RIGHT_U_TURN, else RIGHT_TURN
    4. dx < 0 -> LEFT_U_TURN, else LEFT_TURN

A track invalid at the current step, or with no valid future state, has no type.

Taught in notebook 10 (``notebooks/10_metrics.ipynb``).

Deviations from the paper: none.
"""
from __future__ import annotations

import numpy as np

from mgtr_ref.metrics.config import CHALLENGE, MetricsConfig, TrajectoryType

MAX_SPEED_FOR_STATIONARY = np.float32(2.0)           # m/s
MAX_DISPLACEMENT_FOR_STATIONARY = np.float32(3.0)    # m
MAX_LATERAL_DISPLACEMENT_FOR_STRAIGHT = np.float32(2.5)  # m
MAX_ABS_HEADING_DIFF_FOR_STRAIGHT = np.float32(np.pi / 6)  # rad
NO_TYPE = -1  # returned for tracks that cannot be classified
# Priority of a type when a joint prediction's members disagree (indexed by TrajectoryType):
# STATIONARY < STRAIGHT < STRAIGHT_RIGHT < STRAIGHT_LEFT < RIGHT_TURN < LEFT_TURN < LEFT_U_TURN
# < RIGHT_U_TURN (``motion_metrics.cc``).
TRAJECTORY_PRIORITY = np.array([0, 1, 3, 2, 6, 5, 7, 4])


def wrap_angle_f32(angle: np.ndarray) -> np.ndarray:
    """Wrap float32 angles to [-π, π), computed in float32 like the evaluator's WrapToRange."""
    angle = np.asarray(angle, np.float32)
    two_pi, pi = np.float32(2 * np.pi), np.float32(np.pi)
    return (angle - two_pi * np.floor((angle + pi) / two_pi)).astype(np.float32)


def classify_trajectories(states: np.ndarray, valid: np.ndarray,
                          config: MetricsConfig = CHALLENGE) -> np.ndarray:
    """Trajectory type of every track (spec 5.1).

    Args:
        states: (..., 91, 7) float ground truth ``(x, y, length, width, heading, vx, vy)``.
        valid: (..., 91) bool.
    Returns:
        (...,) int64 ``TrajectoryType`` value, or ``NO_TYPE``.
    """
    states = np.asarray(states, np.float32)
    now = config.track_history_samples
    future_valid = valid[..., now + 1:]                                # (..., 80)
    has_end = future_valid.any(-1)                                     # (...,)
    last = now + future_valid.shape[-1] - np.argmax(future_valid[..., ::-1], -1)  # (...,)
    start = states[..., now, :]                                        # (..., 7)
    end = np.take_along_axis(states, last[..., None, None], -2)[..., 0, :]  # (..., 7)
    delta = end[..., :2].astype(np.float64) - start[..., :2]           # (..., 2)
    final_disp = np.hypot(delta[..., 0], delta[..., 1])
    heading_diff = wrap_angle_f32(end[..., 4] - start[..., 4])
    start_heading = start[..., 4].astype(np.float64)
    cos_h, sin_h = np.cos(start_heading), np.sin(start_heading)
    ndx = delta[..., 0] * cos_h + delta[..., 1] * sin_h                # longitudinal
    ndy = -delta[..., 0] * sin_h + delta[..., 1] * cos_h               # lateral (left +)
    dx, dy = ndx.astype(np.float32), ndy.astype(np.float32)
    max_speed = np.maximum(np.hypot(start[..., 5], start[..., 6]),
                           np.hypot(end[..., 5], end[..., 6]))  # float32
    return _apply_rules(final_disp, heading_diff, ndy, dx, dy, max_speed,
                        valid[..., now] & has_end)


def _apply_rules(final_disp, heading_diff, ndy, dx, dy, max_speed, known) -> np.ndarray:
    """The rule list of the module docstring, applied in order with ``np.select``."""
    stationary = ((max_speed < MAX_SPEED_FOR_STATIONARY)
                  & (final_disp < MAX_DISPLACEMENT_FOR_STATIONARY))
    straightish = np.abs(heading_diff) < MAX_ABS_HEADING_DIFF_FOR_STRAIGHT
    lateral_small = np.abs(ndy) < MAX_LATERAL_DISPLACEMENT_FOR_STRAIGHT
    t = TrajectoryType
    kind = np.select(
        [~known, stationary, straightish & lateral_small, straightish & (dy < 0), straightish,
         (dy < 0) & (dx < 0), dy < 0, dx < 0],
        [NO_TYPE, t.STATIONARY, t.STRAIGHT, t.STRAIGHT_RIGHT, t.STRAIGHT_LEFT,
         t.RIGHT_U_TURN, t.RIGHT_TURN, t.LEFT_U_TURN],
        default=t.LEFT_TURN)
    return kind.astype(np.int64)
