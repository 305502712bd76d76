"""Intention goals (paper Sec. III-C.1): K-means over ground-truth endpoints, per agent type.

"We generate K representative intention goals by adopting K-means clustering algorithm on
endpoints of ground truth trajectories for different types of agents." Each goal is a point
in the agent frame where an agent of that type may be 8 s from now; goal ``k`` seeds the
decoder's query ``k`` (its learned positional embedding, ``decoder``). We cluster, for each
type, the 8 s endpoints (agent frame) of every agent to predict in a training split with
scikit-learn's ``KMeans`` (``K = 64`` in the paper, Sec. IV-B).

A small split may have fewer endpoints of a type than ``K`` (the included samples have three
cyclists). Then that type's goals are its own distinct endpoints plus the K-means centres of
the endpoints of all types that lie farthest from them, and a warning says so; with fewer than
``K`` distinct endpoints overall it is an error. Goals never repeat: two equal goals would make
two queries that no loss can tell apart.

Taught in notebook 08 (``notebooks/08_intention_goals_decoder.ipynb``).

Deviations from the paper: the fallback for types with fewer than ``K`` endpoints (ours).
"""
from __future__ import annotations

import warnings
from pathlib import Path
from typing import Iterable

import numpy as np

from mgtr_ref.inputs.agent_polylines import target_frame
from mgtr_ref.scenario import ObjectType, Scenario
from mgtr_ref.utils import atomic_file, read_npz

GOAL_TYPES = (ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.CYCLIST)


def goal_type_index(object_types):
    """ObjectType -> row of the per-type tables (goals, NMS radii): vehicle 0, pedestrian 1,
    cyclist 2; UNSET and OTHER use the vehicle row. Works on NumPy arrays and torch tensors."""
    pedestrian = object_types == int(ObjectType.PEDESTRIAN)
    cyclist = object_types == int(ObjectType.CYCLIST)
    return pedestrian * 1 + cyclist * 2


def endpoints_by_type(scenarios: Iterable[Scenario], horizon: int = 80) -> dict[int, np.ndarray]:
    """Type -> (n, 2) ground-truth positions ``horizon`` steps after now, in the agent frame."""
    out: dict[int, list] = {int(t): [] for t in GOAL_TYPES}
    for scenario in scenarios:
        end = scenario.current_time_index + horizon
        for required in scenario.tracks_to_predict:
            t = required.track_index
            kind = int(scenario.tracks.object_types[t])
            if kind in out and end < scenario.num_steps and scenario.tracks.valid[t, end]:
                frame = target_frame(scenario, t)
                out[kind].append(frame.points(scenario.tracks.states[t, end, :3])[:2])
    return {k: np.array(v, np.float64).reshape(-1, 2) for k, v in out.items()}


def _kmeans(points: np.ndarray, k: int, seed: int) -> np.ndarray:
    from sklearn.cluster import KMeans  # imported here: the model needs only goal_type_index

    model = KMeans(n_clusters=k, n_init=10, random_state=seed).fit(points)
    centres = model.cluster_centers_
    return centres[np.lexsort((centres[:, 1], centres[:, 0]))]             # stable order


def compute_goals(endpoints: dict[int, np.ndarray], k: int, seed: int = 0) -> np.ndarray:
    """(3, K, 2) float32 goals for vehicle, pedestrian, cyclist (module docstring)."""
    pooled = np.concatenate([endpoints[int(t)] for t in GOAL_TYPES])
    distinct = len(np.unique(pooled, axis=0))
    if distinct < k:
        raise ValueError(f"only {distinct} distinct ground-truth endpoints in the data (of "
                         f"{len(pooled)}), fewer than K = {k} goals: use more scenes or a "
                         "smaller K")
    goals = []
    for t in GOAL_TYPES:
        pts = endpoints[int(t)]
        own = np.unique(pts, axis=0)                                       # (n, 2), n distinct
        if len(own) >= k:
            goals.append(_kmeans(pts, k, seed))
            continue
        warnings.warn(f"{ObjectType(t).name.lower()}: {len(own)} distinct endpoints for K = "
                      f"{k} goals; filling with K-means centres of all types' endpoints",
                      stacklevel=2)
        centres = _kmeans(pooled, k, seed)                                 # (K, 2)
        gap = np.linalg.norm(centres[:, None] - own[None], axis=-1).min(1) if len(own) else \
            np.ones(k)
        fill = centres[np.argsort(-gap, kind="stable")[: k - len(own)]]   # farthest first
        goals.append(np.concatenate([own, fill]))
    return np.stack(goals).astype(np.float32)


def save_goals(path, goals: np.ndarray) -> Path:
    """Write goals (3, K, 2) as ``.npz`` with the type names, atomically, to exactly ``path``
    (no ``.npz`` is appended); returns it."""
    path = Path(path)
    with atomic_file(path) as fh:
        np.savez(fh, goals=goals, types=np.array([t.name for t in GOAL_TYPES]))
    return path


def load_goals(path) -> np.ndarray:
    """Read goals written by ``save_goals``; errors name the file."""
    arrays = read_npz(path, ValueError)
    if "goals" not in arrays:
        raise ValueError(f"{path}: not a goals file (no 'goals' array)")
    goals = arrays["goals"]
    if goals.dtype.kind not in "fiu":
        raise ValueError(f"{path}: goals of dtype {goals.dtype}, expected numbers")
    if goals.ndim != 3 or goals.shape[0] != 3 or goals.shape[2] != 2:
        raise ValueError(f"{path}: goals shape {goals.shape}, expected (3, K, 2)")
    if not np.isfinite(goals).all():
        t, k, _ = np.argwhere(~np.isfinite(goals))[0]
        raise ValueError(f"{path}: goal {k} of {GOAL_TYPES[t].name.lower()} is not finite")
    return goals.astype(np.float32)
