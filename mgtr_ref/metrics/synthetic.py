"""Synthetic evaluator inputs: kinematic ground truth and noisy multi-modal predictions.

Used by the golden-fixture script (``tests/fixtures/metrics/make_fixtures.py``), the speed
benchmark and ``notebooks/10_metrics``. Ground truth follows a unicycle model at 10 Hz with a
per-agent speed, acceleration and yaw rate, so that every trajectory type occurs (stationary,
straight, gentle lane-change-like drifts, turns, U-turns). Predictions are the 2 Hz ground-truth
future plus a per-mode error that grows with time, with a few wild modes.

Deviations from the paper: none (test data, not part of the model).
"""
from __future__ import annotations

import numpy as np

from mgtr_ref.metrics.config import CHALLENGE

# (length, width) mean box size per WOMD object type (unset, vehicle, pedestrian, cyclist, other)
BOX_SIZE = np.array([[1.0, 1.0], [4.6, 1.9], [0.8, 0.8], [1.8, 0.7], [2.0, 1.5]])
TYPICAL_SPEED = np.array([2.0, 9.0, 1.3, 5.0, 3.0])  # m/s
TYPICAL_ACCEL = np.array([0.3, 0.8, 0.15, 0.4, 0.3])  # m/s², standard deviation


def kinematic_tracks(rng, object_type: np.ndarray, steps: int = 91, dt: float = 0.1):
    """(A,) types -> (A, steps, 7) states ``(x, y, length, width, heading, vx, vy)`` float32."""
    a = len(object_type)
    speed0 = TYPICAL_SPEED[object_type] * rng.uniform(0, 1.6, a)
    speed0[rng.random(a) < 0.15] = 0.0                                   # some stand still
    accel = rng.normal(0, 1, a) * TYPICAL_ACCEL[object_type]
    yaw_rate = rng.choice([0.0, 0.02, -0.02, 0.2, -0.2, 0.45, -0.45], a) * rng.uniform(0.5, 1.5, a)
    heading0 = rng.uniform(-np.pi, np.pi, a)
    t = np.arange(steps) * dt                                            # (T,)
    speed = np.clip(speed0[:, None] + accel[:, None] * t, 0, None)       # (A, T)
    heading = heading0[:, None] + yaw_rate[:, None] * t                  # (A, T)
    vx, vy = speed * np.cos(heading), speed * np.sin(heading)
    x = rng.uniform(-40, 40, a)[:, None] + np.cumsum(vx * dt, 1) - vx[:, :1] * dt
    y = rng.uniform(-40, 40, a)[:, None] + np.cumsum(vy * dt, 1) - vy[:, :1] * dt
    size = BOX_SIZE[object_type] * rng.uniform(0.85, 1.15, (a, 2))       # (A, 2)
    wrapped = (heading + np.pi) % (2 * np.pi) - np.pi
    states = np.stack([x, y, np.broadcast_to(size[:, :1], x.shape),
                       np.broadcast_to(size[:, 1:], x.shape), wrapped, vx, vy], -1)
    return states.astype(np.float32)


def noisy_predictions(rng, future_xy: np.ndarray, num_modes: int, noise: float = 1.0):
    """(A, 16, 2) ground truth at 2 Hz -> (A, K, 16, 2) predictions and (A, K) raw scores."""
    a, steps, _ = future_xy.shape
    growth = np.linspace(0.1, 1.0, steps)[None, None, :, None]           # error grows with time
    drift = rng.normal(0, noise, (a, num_modes, 1, 2)) * growth * 3      # per-mode bias
    jitter = rng.normal(0, noise * 0.15, (a, num_modes, steps, 2))
    wild = rng.random((a, num_modes, 1, 1)) < 0.1                        # a few far-off modes
    pred = future_xy[:, None] + drift + jitter + wild * rng.normal(0, 15, (a, num_modes, 1, 2))
    score = rng.random((a, num_modes)).astype(np.float32)
    return pred.astype(np.float32), score


def random_inputs(rng, batch: int, agents: int, num_modes: int = 6, noise: float = 1.0,
                  invalid_fraction: float = 0.05, predict: int | None = None) -> dict:
    """A whole batch of op inputs (``mgtr_ref.metrics.inputs`` layout) with random scenes.

    Each row has ``agents`` agents of random types; the first ``predict`` (default all) are
    single-agent groups. A fraction of states is invalid (zeros, as Scenario protos store them).
    """
    predict = agents if predict is None else predict
    cfg = CHALLENGE
    types = rng.choice([1, 1, 1, 2, 2, 3], (batch, agents))
    gt = np.stack([kinematic_tracks(rng, row) for row in types])         # (B, A, 91, 7)
    valid = rng.random(gt.shape[:3]) >= invalid_fraction                 # (B, A, 91)
    gt[~valid] = 0.0
    future = gt[:, :predict][:, :, cfg.track_indices(), :2]              # (B, M, 16, 2)
    pred, score = noisy_predictions(rng, future.reshape(-1, 16, 2), num_modes, noise)
    return {
        "prediction_trajectory": pred.reshape(batch, predict, num_modes, 1, 16, 2),
        "prediction_score": score.reshape(batch, predict, num_modes),
        "ground_truth_trajectory": gt, "ground_truth_is_valid": valid,
        "object_type": types.astype(np.int64),
        "prediction_ground_truth_indices":
            np.tile(np.arange(predict)[None, :, None], (batch, 1, 1)),
        "prediction_ground_truth_indices_mask": np.ones((batch, predict, 1), bool),
    }
