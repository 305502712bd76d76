"""Worked solutions of the checkable exercises (teachers only: left out of the student book).

Each ``solve_NN_M()`` answers exercise NN.M the way a student could, from the notebook's own
objects, and by another route than ``mgtr_ref.exercises`` computes it; ``tests/test_exercises.py``
runs every one through ``mgtr_ref.exercises.check``, so the solutions stay right as the code
changes. Run this file to print them all.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
HANDMADE = ROOT / "data_samples" / "handmade_intersection.tfrecord"
TOWN = ROOT / "data_samples" / "town" / "samples.tfrecord-00000-of-00001"


def solve_04_1() -> int:
    """Granularities are cut independently, so the (10, 20) and (40,) polylines just add up."""
    from mgtr_ref.inputs.config import paper
    from mgtr_ref.inputs.map_polylines import map_polylines
    from mgtr_ref.io import read_scenarios

    scene = read_scenarios(HANDMADE)[0]
    two = map_polylines(scene, paper())
    forty = map_polylines(scene, replace(paper(), map_polyline_points=(40,)))
    return len(two.granularity) + len(forty.granularity)


def solve_05_1() -> int:
    """A 3.2 m cell groups 8 x 8 base cells of 0.4 m; count the distinct cells that hold one."""
    from mgtr_ref.io import read_scenarios
    from mgtr_ref.lidar_net.extractor import extract

    out = extract(read_scenarios(TOWN)[0].lidar.points)
    return len(np.unique(np.floor_divide(out.keys, [8, 8, 1]), axis=0))


def solve_06_3() -> int:
    """Sort the map tokens by distance to the pedestrian's search centre, keep 120, count the
    10-point ones (granularity 0)."""
    from mgtr_ref.inputs.config import InputConfig
    from mgtr_ref.inputs.context_search import search_centre
    from mgtr_ref.inputs.map_polylines import map_polylines
    from mgtr_ref.io import read_scenarios
    from mgtr_ref.scenario import ObjectType

    scene = read_scenarios(TOWN)[4]
    walker = next(r.track_index for r in scene.tracks_to_predict
                  if scene.tracks.object_types[r.track_index] == ObjectType.PEDESTRIAN)
    cfg = InputConfig(num_map_tokens=120, num_lidar_tokens=60)
    maps = map_polylines(scene, cfg)
    state = scene.tracks.states[walker, 10]
    centre = search_centre(state[:2], float(state[6]), state[7:9], cfg)
    distance = np.linalg.norm(maps.positions[:, :2] - centre, axis=1)
    kept = np.argsort(distance, kind="stable")[:120]
    return int((maps.granularity[kept] == 0).sum())


def solve_10_3() -> float:
    """Scan the speeds: the first at which 2.5 m fits inside the scaled 3 m lateral threshold."""
    from mgtr_ref.metrics.motion_metrics import _speed_scale

    speeds = np.arange(0.0, 15.0, 0.001)
    hit = 2.5 <= 3.0 * _speed_scale(speeds.astype(np.float32), _config())
    return float(speeds[np.argmax(hit)])


def _config():
    from mgtr_ref.metrics.config import CHALLENGE

    return CHALLENGE


def solve_10_4() -> bool:
    """Multiply every score of one object type by the same factor: the order inside each bucket
    (one object type) is unchanged, so mAP is too."""
    from mgtr_ref.metrics import check_inputs, compute_motion_metrics
    from mgtr_ref.metrics.synthetic import random_inputs

    arrays = random_inputs(np.random.default_rng(5), batch=10, agents=5, noise=1.5)
    per_type = {1: 10.0, 2: 0.1, 3: 2.0}
    factor = np.vectorize(lambda t: per_type.get(int(t), 1.0))(arrays["object_type"])
    scaled = dict(arrays, prediction_score=arrays["prediction_score"] * factor[..., None])
    before = compute_motion_metrics(check_inputs(arrays)).values["mAP"]
    after = compute_motion_metrics(check_inputs(scaled)).values["mAP"]
    return bool(np.abs(before - after).max() > 0)


def solve_12_2() -> int:
    """Vehicles to predict whose current or future position comes within 30 m of a cone point."""
    from scipy.spatial import cKDTree

    from mgtr_ref.io import read_scenarios
    from mgtr_ref.scenario import LidarClass, ObjectType

    count = 0
    for scene in read_scenarios(TOWN):
        cones = scene.lidar.points_world()[scene.lidar.labels == LidarClass.CONSTRUCTION_CONE,
                                           :2]
        if not len(cones):
            continue
        tree = cKDTree(cones)
        for r in scene.tracks_to_predict:
            i = r.track_index
            if scene.tracks.object_types[i] != ObjectType.VEHICLE:
                continue
            path = scene.tracks.states[i, 10:, :2][scene.tracks.valid[i, 10:]]
            if len(path) and tree.query(path)[0].min() <= 30.0:
                count += 1
    return count


SOLUTIONS = {"04.1": solve_04_1, "05.1": solve_05_1, "06.3": solve_06_3, "10.3": solve_10_3,
             "10.4": solve_10_4, "12.2": solve_12_2}

if __name__ == "__main__":
    from mgtr_ref.exercises import check

    for name, solve in SOLUTIONS.items():
        answer = solve()
        print(f"{name}: {answer!r}", end="  ")
        check(name, answer)
