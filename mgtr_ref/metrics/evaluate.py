"""Score the project's ``Predictions`` on WOMD scenarios with the official metrics.

``scenario_inputs`` builds the op's arrays (``mgtr_ref.metrics.inputs``) from scenarios: one
batch row per scenario, every track as ground truth (the overlap rate needs all of them), one
single-agent group per entry of ``tracks_to_predict``, in its order. Object ids are the
column indices (which the op requires; see ``inputs``). Trajectories at 10 Hz are subsampled to
the evaluator's 2 Hz steps (indices 4, 9, ..., 79: 0.5 ... 8.0 s).

Choices where the op has none (it scores whatever arrays it gets):
* A track to predict without a prediction is an error, as is a prediction for a scenario not in
  the data; predictions for other tracks are ignored (the challenge scores only
  ``tracks_to_predict``).
* With more than 6 modes, the 6 highest-scored are kept (the op would keep the first 6 by index).

Taught in notebook 10 (``notebooks/10_metrics.ipynb``).

Deviations from the paper: none.
"""
from __future__ import annotations

from typing import Iterable

import numpy as np

from mgtr_ref.metrics.config import CHALLENGE, MetricsConfig
from mgtr_ref.metrics.inputs import MetricsInputs, check_inputs
from mgtr_ref.metrics.motion_metrics import compute_motion_metrics
from mgtr_ref.metrics.result import MotionMetrics
from mgtr_ref.predictions import Predictions, PredictionsError
from mgtr_ref.scenario import Scenario

_GT_COLUMNS = [0, 1, 3, 4, 6, 7, 8]  # STATE_FIELDS -> x, y, length, width, heading, vx, vy


def _check_scenario(scenario: Scenario, config: MetricsConfig) -> None:
    if scenario.num_steps != config.num_track_steps or \
            scenario.current_time_index != config.track_history_samples:
        raise PredictionsError(
            f"scenario {scenario.scenario_id}: {scenario.num_steps} steps with current index "
            f"{scenario.current_time_index}; the evaluator needs {config.num_track_steps} steps "
            f"and index {config.track_history_samples} (test-split scenes have no future)")


def _top_modes(trajectory: np.ndarray, score: np.ndarray, keep: int):
    """Keep the ``keep`` highest-scored modes, highest first: (K, 16, 2), (K,) -> (k, ...)."""
    order = np.argsort(-score, kind="stable")[:keep]
    return trajectory[order], score[order]


def _empty_inputs(scenarios: list[Scenario], k: int, config: MetricsConfig) -> dict:
    """Zero-filled op arrays for these scenarios, ``k`` modes, single-agent groups."""
    b = len(scenarios)
    a = max(len(s.tracks.ids) for s in scenarios)
    m = max(max(len(s.tracks_to_predict) for s in scenarios), 1)
    return {"prediction_trajectory": np.zeros((b, m, k, 1, config.num_prediction_steps, 2),
                                              np.float32),
            "prediction_score": np.zeros((b, m, k), np.float32),
            "ground_truth_trajectory": np.zeros((b, a, config.num_track_steps, 7), np.float32),
            "ground_truth_is_valid": np.zeros((b, a, config.num_track_steps), bool),
            "object_type": np.zeros((b, a), np.int64),
            "prediction_ground_truth_indices": np.zeros((b, m, 1), np.int64),
            "prediction_ground_truth_indices_mask": np.zeros((b, m, 1), bool),
            "scenario_id": np.array([s.scenario_id for s in scenarios])}


def scenario_inputs(scenarios: Iterable[Scenario], predictions: Predictions,
                    config: MetricsConfig = CHALLENGE) -> MetricsInputs:
    """The op's input arrays for these scenarios and predictions (module docstring)."""
    scenarios = list(scenarios)
    if not scenarios:
        raise PredictionsError("no scenarios to evaluate")
    index = {key: i for i, key in enumerate(zip(predictions.scenario_id.tolist(),
                                                predictions.track_id.tolist(), strict=True))}
    unknown = set(predictions.scenario_id.tolist()) - {s.scenario_id for s in scenarios}
    if unknown:
        raise PredictionsError(f"predictions name scenario {sorted(unknown)[0]!r}, which is not "
                               "in the data")
    k = min(predictions.trajectory.shape[1], config.max_predictions)
    out = _empty_inputs(scenarios, k, config)
    traj = predictions.at_2hz()
    for row, scenario in enumerate(scenarios):  # one batch row per scenario
        _check_scenario(scenario, config)
        tracks = scenario.tracks
        out["ground_truth_trajectory"][row, : len(tracks.ids)] = tracks.states[..., _GT_COLUMNS]
        out["ground_truth_is_valid"][row, : len(tracks.ids)] = tracks.valid
        out["object_type"][row, : len(tracks.ids)] = tracks.object_types
        for slot, required in enumerate(scenario.tracks_to_predict):
            track_id = int(tracks.ids[required.track_index])
            i = index.get((scenario.scenario_id, track_id))
            if i is None:
                raise PredictionsError(f"scenario {scenario.scenario_id}: track {track_id} is to "
                                       "be predicted but has no prediction")
            t, sc = _top_modes(traj[i], predictions.score[i], k)
            out["prediction_trajectory"][row, slot, : len(sc), 0] = t
            out["prediction_score"][row, slot, : len(sc)] = sc
            out["prediction_ground_truth_indices"][row, slot, 0] = required.track_index
            out["prediction_ground_truth_indices_mask"][row, slot, 0] = True
    return check_inputs(out, "scenario_inputs", config)


def evaluate_predictions(scenarios: Iterable[Scenario], predictions: Predictions,
                         config: MetricsConfig = CHALLENGE) -> MotionMetrics:
    """Official WOMD motion metrics of ``predictions`` on ``scenarios``."""
    return compute_motion_metrics(scenario_inputs(scenarios, predictions, config), config)
