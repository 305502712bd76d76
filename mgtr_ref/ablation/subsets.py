"""The test agents where LiDAR should matter (paper Sec. I and Fig. 3), picked per scene.

* ``pedestrian_unmapped``: pedestrians to predict of which at least ``WALK_SHARE`` (half) of
  the valid future positions lie on walkable ground that the LiDAR sweep shows (a sidewalk,
  walkable or curb point within ``NEAR_POINT`` = 1 m) and the map does not (outside every
  crosswalk polygon, the only walkable ground a WOMD map draws).
* ``vehicle_construction``: vehicles to predict whose current position or any valid future
  position comes within ``NEAR_WORKS`` = 15 m of a construction-cone point of the sweep (the
  sample town puts cones and barriers on every construction zone).

Both read only the scene's LiDAR labels and ground truth, never a model, so every row of the
ablation is scored on the same agents. ``restrict(scenarios, subset)`` returns the scenes with
their ``tracks_to_predict`` cut down to a subset (scenes without one left out), ready for
``evaluate_predictions``.

Taught in notebook 11 (``notebooks/11_ablation.ipynb``).

Deviations from the paper: the paper shows these cases (Fig. 3) but does not score them apart;
the subsets and their thresholds are ours.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from mgtr_ref.scenario import LidarClass, ObjectType, Scenario
from mgtr_ref.town.stats import on_unmapped_walkable

NEAR_POINT = 1.0    # m: a position is on ground the sweep shows within this of its points
WALK_SHARE = 0.5    # of a pedestrian's future positions on unmapped walkable ground
NEAR_WORKS = 15.0   # m from a construction-cone point
SUBSETS = ("pedestrian_unmapped", "vehicle_construction")


def subset_tracks(scenario: Scenario, near_works: float = NEAR_WORKS,
                  walk_share: float = WALK_SHARE) -> dict[str, list[int]]:
    """Per subset, the track indices of this scene's tracks to predict that belong to it
    (``near_works``, ``walk_share``: the thresholds of the module docstring)."""
    from scipy.spatial import cKDTree

    now = scenario.current_time_index
    t = scenario.tracks
    cones = (scenario.lidar.points_world()[scenario.lidar.labels ==
                                           LidarClass.CONSTRUCTION_CONE, :2]
             if scenario.lidar is not None else np.zeros((0, 2)))
    cone_tree = cKDTree(cones) if len(cones) else None
    out: dict[str, list[int]] = {name: [] for name in SUBSETS}
    for required in scenario.tracks_to_predict:
        i = required.track_index
        future = t.states[i, now + 1:, :2][t.valid[i, now + 1:]]           # (F, 2)
        if t.object_types[i] == ObjectType.PEDESTRIAN and len(future):
            if on_unmapped_walkable(scenario, future, NEAR_POINT).mean() >= walk_share:
                out["pedestrian_unmapped"].append(i)
        if t.object_types[i] == ObjectType.VEHICLE and cone_tree is not None:
            path = np.concatenate([t.states[i, now: now + 1, :2][t.valid[i, now: now + 1]],
                                   future])
            if len(path) and (cone_tree.query(path, distance_upper_bound=near_works)[0]
                              < np.inf).any():
                out["vehicle_construction"].append(i)
    return out


def restrict(scenarios: list[Scenario], tracks: list[dict[str, list[int]]],
             subset: str) -> list[Scenario]:
    """The scenes that have agents of ``subset`` (``tracks``: ``subset_tracks`` of each
    scene), each keeping only those as its tracks to predict."""
    if subset not in SUBSETS:
        raise ValueError(f"subset must be one of {SUBSETS}, got {subset!r}")
    out = []
    for scenario, chosen in zip(scenarios, tracks, strict=True):
        keep = [r for r in scenario.tracks_to_predict if r.track_index in chosen[subset]]
        if keep:
            out.append(replace(scenario, tracks_to_predict=keep))
    return out
