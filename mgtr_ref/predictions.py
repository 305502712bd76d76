"""The project's prediction contract: K scored trajectories per agent, and its ``.npz`` file.

Whatever predicts (the MGTR model, a baseline, a hand-made test) hands the evaluator, the
submission writer and the pictures one ``Predictions``::

    scenario_id  (P,) str        WOMD scenario id of each predicted agent
    track_id     (P,) int64      WOMD track id (``Tracks.ids``), not the track index
    trajectory   (P, K, T, 2) float32  future x, y in the world frame, one row per step after
                                 the current one: T = 80 (10 Hz, 0.1 ... 8.0 s) or
                                 T = 16 (2 Hz, 0.5 ... 8.0 s)
    score        (P, K) float32  confidence of each mode (need not sum to one; see below)
    track_index  (P,) int64      optional: index into ``Scenario.tracks`` (-1 where unknown)

Scores are used as given: the official mAP compares them *across agents*, so calibration
matters and a renormalisation changes mAP (``notebooks/10_metrics``). ``save`` / ``load`` use an
uncompressed ``.npz`` with these arrays (``track_index`` only when known); ``load`` checks
every shape and value and names the file and the array in its errors.

Taught in notebook 10 (``notebooks/10_metrics.ipynb``).

Deviations from the paper: none (the paper does not describe file formats).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mgtr_ref.utils import atomic_file, read_npz

FIELDS = ("scenario_id", "track_id", "trajectory", "score")
STEPS_10HZ, STEPS_2HZ = 80, 16


class PredictionsError(ValueError):
    """Predictions that cannot be evaluated; the message names the source and the array."""


@dataclass(frozen=True)
class Predictions:
    """K scored future trajectories per agent (shapes in the module docstring)."""

    scenario_id: np.ndarray
    track_id: np.ndarray
    trajectory: np.ndarray
    score: np.ndarray
    track_index: np.ndarray | None = None

    def __post_init__(self) -> None:
        check_predictions(self, "predictions")

    def __len__(self) -> int:
        return len(self.track_id)

    def at_2hz(self) -> np.ndarray:
        """(P, K, 16, 2) the trajectories at the evaluator's 2 Hz steps (0.5, 1.0, ... 8.0 s)."""
        if self.trajectory.shape[2] == STEPS_2HZ:
            return self.trajectory
        return self.trajectory[:, :, 4::5]  # 10 Hz steps 5, 10, ..., 80 (track 15 ... 90)

    def of_scenarios(self, scenarios) -> "Predictions":
        """The rows of these scenarios only (``Scenario`` objects or ids): the evaluator
        refuses predictions for scenes it is not given, so a part of the scenes is scored
        with the matching part of the predictions."""
        ids = [getattr(s, "scenario_id", s) for s in scenarios]
        keep = np.isin(self.scenario_id, ids)
        return Predictions(self.scenario_id[keep], self.track_id[keep], self.trajectory[keep],
                           self.score[keep], track_index=None if self.track_index is None
                           else self.track_index[keep])

    def save(self, path) -> Path:
        """Write the ``.npz`` file atomically (a failure leaves any existing file intact)."""
        path = Path(path)
        extra = {} if self.track_index is None else {"track_index": self.track_index}
        with atomic_file(path) as fh:
            np.savez(fh, **{name: getattr(self, name) for name in FIELDS}, **extra)
        return path

    @classmethod
    def load(cls, path) -> "Predictions":
        """Read and check a file written by ``save`` (or by any tool with the same layout)."""
        path = Path(path)
        arrays = read_npz(path, PredictionsError)
        missing = [name for name in FIELDS if name not in arrays]
        if missing:
            raise PredictionsError(f"{path}: missing array {missing[0]!r} (need {FIELDS})")
        arrays["scenario_id"] = np.asarray(arrays["scenario_id"]).astype(str)
        try:
            return cls(**{name: arrays[name] for name in FIELDS},
                       track_index=arrays.get("track_index"))
        except PredictionsError as exc:
            raise PredictionsError(str(exc).replace("predictions:", f"{path}:", 1)) from None


def _whole_numbers(values, name: str, source: str) -> np.ndarray:
    """``values`` as int64, refusing what would change in the cast: a track id of 2.5 is not
    track 2, and text is not an id."""
    array = np.asarray(values)
    if array.dtype.kind in "iu":
        return array.astype(np.int64)
    if array.dtype.kind not in "fb":
        raise PredictionsError(f"{source}: {name} has dtype {array.dtype}, expected integers")
    whole = np.isfinite(array) & (array == np.round(array)) if array.dtype.kind == "f" else \
        np.ones(array.shape, bool)
    if not whole.all():
        index = tuple(int(i) for i in np.argwhere(~whole)[0])
        raise PredictionsError(f"{source}: {name} at index {index} is {array[index]}, not a "
                               "whole number")
    return array.astype(np.int64)


def check_predictions(p: Predictions, source: str) -> None:
    """Shapes, dtypes, finiteness and unique (scenario, track) keys; raise ``PredictionsError``."""
    object.__setattr__(p, "scenario_id", np.asarray(p.scenario_id).astype(str))
    object.__setattr__(p, "track_id", _whole_numbers(p.track_id, "track_id", source))
    object.__setattr__(p, "trajectory", np.asarray(p.trajectory, np.float32))
    object.__setattr__(p, "score", np.asarray(p.score, np.float32))
    if p.track_index is not None:
        object.__setattr__(p, "track_index", _whole_numbers(p.track_index, "track_index",
                                                            source))
        if p.track_index.shape != p.track_id.shape:
            raise PredictionsError(f"{source}: track_index shape {p.track_index.shape}, "
                                   f"expected {p.track_id.shape}")
    num = len(p.track_id)
    if p.scenario_id.shape != (num,) or p.track_id.ndim != 1:
        raise PredictionsError(f"{source}: scenario_id {p.scenario_id.shape} and track_id "
                               f"{p.track_id.shape} must both be (P,)")
    t = p.trajectory
    if t.ndim != 4 or t.shape[0] != num or t.shape[3] != 2 or t.shape[2] not in (STEPS_10HZ,
                                                                                  STEPS_2HZ):
        raise PredictionsError(f"{source}: trajectory shape {t.shape}, expected ({num}, K, 80 "
                               "or 16, 2)")
    if t.shape[1] < 1 or p.score.shape != t.shape[:2]:
        raise PredictionsError(f"{source}: score shape {p.score.shape}, expected {t.shape[:2]}"
                               " with K >= 1")
    for name, values in (("trajectory", t), ("score", p.score)):
        bad = ~np.isfinite(values)
        if bad.any():
            index = tuple(int(i) for i in np.argwhere(bad)[0])
            raise PredictionsError(f"{source}: {name} at index {index} is not finite "
                                   f"(scenario {p.scenario_id[index[0]]}, track "
                                   f"{p.track_id[index[0]]})")
    keys = list(zip(p.scenario_id.tolist(), p.track_id.tolist(), strict=True))
    if len(set(keys)) != len(keys):
        raise PredictionsError(f"{source}: some (scenario_id, track_id) pair appears twice")
