"""The evaluator's input arrays, checked: the contract of ``compute_motion_metrics``.

The official op (``py_metrics_ops.motion_metrics``) takes one batch row per scenario; the same
arrays, under the same names, are the ``.npz`` layout of the golden-fixture script
(``tests/fixtures/metrics/make_fixtures.py``, which runs the official op on them)
and of ``mgtr-ref metrics``::

    prediction_trajectory                 (B, M, K, N, 16, 2) float  M groups, K joint modes,
                                                                     N agents per group, 2 Hz
    prediction_score                      (B, M, K) float            raw scores, not normalised
    ground_truth_trajectory               (B, A, 91, 7) float        x, y, length, width,
                                                                     heading, vx, vy
    ground_truth_is_valid                 (B, A, 91) bool
    object_type                           (B, A) int                 0 unset, 1 vehicle, 2
                                                                     pedestrian, 3 cyclist, 4 other
    prediction_ground_truth_indices       (B, M, N) int              agent column of each member
    prediction_ground_truth_indices_mask  (B, M, N) bool             member present
    object_id (optional)                  (B, A) int                 default: 0..A-1 per row
    scenario_id (optional)                (B,) str                   default: "0", "1", ...

Where the op would abort or read out of bounds, we raise ``MetricsInputError`` naming the
array and the first offending index instead: wrong shapes, indices outside ``[0, A)``, NaN or
inf in any value the op reads, unknown object types, object ids that are not unique or not in
``[0, A)`` (the op uses them as column indices), duplicate scenario ids (the op would merge those
rows into one scenario), a row whose agents are all invalid while it has a group.

Deviations from the paper: none.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from mgtr_ref.metrics.config import CHALLENGE, MetricsConfig
from mgtr_ref.utils import read_npz

REQUIRED = ("prediction_trajectory", "prediction_score", "ground_truth_trajectory",
            "ground_truth_is_valid", "object_type", "prediction_ground_truth_indices",
            "prediction_ground_truth_indices_mask")


class MetricsInputError(ValueError):
    """Evaluator inputs the official op could not score; the message names array and index."""


@dataclass(frozen=True)
class MetricsInputs:
    """Checked evaluator inputs (shapes in the module docstring), cast as the op casts them."""

    prediction_trajectory: np.ndarray   # (B, M, K, N, 16, 2) float32
    prediction_score: np.ndarray        # (B, M, K) float32
    ground_truth_trajectory: np.ndarray  # (B, A, 91, 7) float32
    ground_truth_is_valid: np.ndarray   # (B, A, 91) bool
    object_type: np.ndarray             # (B, A) int64
    prediction_ground_truth_indices: np.ndarray       # (B, M, N) int64
    prediction_ground_truth_indices_mask: np.ndarray  # (B, M, N) bool
    object_id: np.ndarray               # (B, A) int64
    scenario_id: np.ndarray             # (B,) str


def _fail(source: str, name: str, message: str):
    raise MetricsInputError(f"{source}: {name}: {message}")


def _first_bad(mask: np.ndarray) -> tuple:
    return tuple(int(i) for i in np.argwhere(mask)[0])


def _check_shapes(a: Mapping[str, np.ndarray], source: str, config: MetricsConfig) -> None:
    pred, gt = a["prediction_trajectory"], a["ground_truth_trajectory"]
    if pred.ndim != 6 or pred.shape[-2:] != (config.num_prediction_steps, 2):
        _fail(source, "prediction_trajectory", f"shape {pred.shape}, expected (B, M, K, N, "
              f"{config.num_prediction_steps}, 2); 10 Hz futures must be subsampled to 2 Hz "
              "first (traj[..., 4::5, :])")
    b, m, k, n = pred.shape[:4]
    if k < 1:
        _fail(source, "prediction_trajectory", "K = 0: every group needs at least one prediction")
    if gt.ndim != 4 or gt.shape[0] != b or gt.shape[2:] != (config.num_track_steps, 7):
        _fail(source, "ground_truth_trajectory",
              f"shape {gt.shape}, expected ({b}, A, {config.num_track_steps}, 7)")
    a_ = gt.shape[1]
    expected = {"prediction_score": (b, m, k), "ground_truth_is_valid": gt.shape[:3],
                "object_type": (b, a_), "prediction_ground_truth_indices": (b, m, n),
                "prediction_ground_truth_indices_mask": (b, m, n), "object_id": (b, a_),
                "scenario_id": (b,)}
    for name, shape in expected.items():
        if name in a and a[name].shape != shape:
            _fail(source, name, f"shape {a[name].shape}, expected {shape}")


def _check_values(a: dict, source: str) -> None:
    """Finite numbers, known types, indices in range, unique ids (see the module docstring)."""
    num_agents = a["ground_truth_trajectory"].shape[1]
    mask = a["prediction_ground_truth_indices_mask"]
    used = mask.any(-1)                                                   # (B, M) group exists
    for name, bad in (
            ("prediction_trajectory",
             ~np.isfinite(a["prediction_trajectory"]) & mask[:, :, None, :, None, None]),
            ("prediction_score", ~np.isfinite(a["prediction_score"]) & used[..., None]),
            ("ground_truth_trajectory", ~np.isfinite(a["ground_truth_trajectory"])),
            ("object_type", (a["object_type"] < 0) | (a["object_type"] > 4)),
            ("prediction_ground_truth_indices",
             mask & ((a["prediction_ground_truth_indices"] < 0)
                     | (a["prediction_ground_truth_indices"] >= num_agents)))):
        if bad.any():
            what = "is not finite" if "indices" not in name and "type" not in name else (
                "is outside [0, A)" if "indices" in name else "is not a WOMD ObjectType (0-4)")
            _fail(source, name, f"value at index {_first_bad(bad)} {what}")
    ids = a["object_id"]
    if ((ids < 0) | (ids >= num_agents)).any():
        _fail(source, "object_id", f"value at index {_first_bad((ids < 0) | (ids >= num_agents))}"
              " is outside [0, A): the official op indexes columns with object ids")
    if (np.sort(ids, 1)[:, 1:] == np.sort(ids, 1)[:, :-1]).any():
        _fail(source, "object_id", "ids repeat within a row")
    if len(set(a["scenario_id"].tolist())) != len(a["scenario_id"]):
        _fail(source, "scenario_id", "ids repeat: the op would merge those rows")
    no_track = used.any(1) & ~a["ground_truth_is_valid"].any((1, 2))
    if no_track.any():
        _fail(source, "ground_truth_is_valid", f"row {int(np.argmax(no_track))} has predictions "
              "but no valid agent at all")


def check_inputs(arrays: Mapping[str, np.ndarray], source: str = "inputs",
                 config: MetricsConfig = CHALLENGE) -> MetricsInputs:
    """Check and cast the op's input arrays (see the module docstring); ``source`` names them."""
    missing = [name for name in REQUIRED if name not in arrays]
    if missing:
        _fail(source, missing[0], "missing (required: " + ", ".join(REQUIRED) + ")")
    a = {name: np.asarray(value) for name, value in arrays.items()}
    b, num_agents = a["object_type"].shape[:2] if a["object_type"].ndim == 2 else (-1, -1)
    a.setdefault("object_id", np.tile(np.arange(num_agents, dtype=np.int64), (max(b, 0), 1)))
    a.setdefault("scenario_id", np.array([str(i) for i in range(max(b, 0))]))
    _check_shapes(a, source, config)
    a = {
        "prediction_trajectory": a["prediction_trajectory"].astype(np.float32),
        "prediction_score": a["prediction_score"].astype(np.float32),
        "ground_truth_trajectory": a["ground_truth_trajectory"].astype(np.float32),
        "ground_truth_is_valid": a["ground_truth_is_valid"].astype(bool),
        "object_type": a["object_type"].astype(np.int64),
        "prediction_ground_truth_indices": a["prediction_ground_truth_indices"].astype(np.int64),
        "prediction_ground_truth_indices_mask":
            a["prediction_ground_truth_indices_mask"].astype(bool),
        "object_id": a["object_id"].astype(np.int64),
        "scenario_id": np.array([str(s) for s in a["scenario_id"]]),
    }
    _check_values(a, source)
    return MetricsInputs(**a)


def load_inputs(path, config: MetricsConfig = CHALLENGE) -> MetricsInputs:
    """Read and check an oracle-layout ``.npz`` file; errors name the file and the array."""
    return check_inputs(read_npz(path, MetricsInputError), str(path), config)
