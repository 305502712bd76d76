"""Checks for the notebooks' exercises that have one right answer.

    from mgtr_ref.exercises import check
    check("04.1", 123)          # prints "04.1: right" or why not, returns True or False

Each check computes its answer from the package itself, on the same data the notebook uses, so
it stays right as the code changes; it never shows the answer, only whether the student's is
right, and a hint when it is not. ``EXERCISES`` lists them (``describe(id)`` prints the
question). The worked solutions live apart, in the teacher's folder of the book
(``book/teacher/solutions.py``, left out of the student book), and a test runs every solution
through its check.

Exercises with open answers (why, what would change) have no check.

Deviations from the paper: none (teaching material).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from mgtr_ref.course import HANDMADE, TOWN



def _data(path: Path) -> Path:
    if not path.exists():
        raise FileNotFoundError(f"{path}: the exercise checks read the repository's "
                                "data_samples (run them from a clone of the repository)")
    return path


@dataclass(frozen=True)
class Exercise:
    """One checkable exercise: its question, how to compute its answer, how close is right."""

    id: str
    question: str
    answer: Callable[[], object]
    kind: str = "count"          # "count" (exact integer), "number" (within tolerance), "yes/no"
    tolerance: float = 0.0
    hint: str = ""


def _polylines_with_40_points() -> int:
    from mgtr_ref.inputs.config import paper
    from mgtr_ref.inputs.map_polylines import map_polylines
    from mgtr_ref.io import read_scenarios

    scene = read_scenarios(_data(HANDMADE))[0]
    config = replace(paper(), map_polyline_points=(10, 20, 40))
    return int(len(map_polylines(scene, config).granularity))


def _voxels_at_3_2_m() -> int:
    from mgtr_ref.inputs.lidar_voxels import pool
    from mgtr_ref.io import read_scenarios
    from mgtr_ref.lidar_net.extractor import extract

    out = extract(read_scenarios(_data(TOWN))[0].lidar.points)
    return int(len(pool(out.keys, out.features, 8)[0]))


def _fine_tokens_of_the_pedestrian() -> int:
    from mgtr_ref.inputs.config import InputConfig
    from mgtr_ref.inputs.context_search import nearest_tokens, search_centre
    from mgtr_ref.inputs.map_polylines import map_polylines
    from mgtr_ref.io import read_scenarios
    from mgtr_ref.scenario import ObjectType

    scene = read_scenarios(_data(TOWN))[4]                  # notebook 06's scene
    types = scene.tracks.object_types
    walker = next(r.track_index for r in scene.tracks_to_predict
                  if types[r.track_index] == ObjectType.PEDESTRIAN)
    small = InputConfig(num_map_tokens=120, num_lidar_tokens=60)
    maps = map_polylines(scene, small)
    state = scene.tracks.states[walker, scene.current_time_index]
    centre = search_centre(state[:2], float(state[6]), state[7:9], small)
    kept = nearest_tokens(maps.positions[:, :2], centre, small.num_map_tokens)
    return int((maps.granularity[kept] == 0).sum())


def _speed_for_a_lateral_hit() -> float:
    from mgtr_ref.metrics.config import CHALLENGE

    c = CHALLENGE
    scale = 2.5 / c.lateral_miss_thresholds[-1]              # the scale that makes 2.5 m a hit
    fraction = (scale - c.speed_scale_lower) / (c.speed_scale_upper - c.speed_scale_lower)
    return float(c.speed_lower_bound + fraction * (c.speed_upper_bound - c.speed_lower_bound))


def _map_changes_with_per_type_scaling() -> bool:
    from mgtr_ref.metrics import check_inputs, compute_motion_metrics
    from mgtr_ref.metrics.synthetic import random_inputs

    arrays = random_inputs(np.random.default_rng(0), batch=20, agents=6, noise=2.0)
    factor = np.array([1.0, 3.0, 0.2, 7.0, 1.0])[arrays["object_type"]]  # per object type
    scaled = dict(arrays, prediction_score=arrays["prediction_score"] * factor[..., None])
    a = compute_motion_metrics(check_inputs(arrays)).values["mAP"]
    b = compute_motion_metrics(check_inputs(scaled)).values["mAP"]
    return bool(not np.array_equal(a, b))


def _vehicles_within_30_m_of_cones() -> int:
    from mgtr_ref.ablation import subsets
    from mgtr_ref.io import read_scenarios

    return int(sum(len(subsets.subset_tracks(s, near_works=30.0)["vehicle_construction"])
                   for s in read_scenarios(_data(TOWN))))


EXERCISES = {e.id: e for e in (
    Exercise("04.1", "How many map polylines does the scene have with a third granularity of "
             "40 points (map_polyline_points = (10, 20, 40))?", _polylines_with_40_points,
             hint="count the polylines of all three granularities together"),
    Exercise("05.1", "How many pooled voxels does a third granularity of 3.2 m "
             "(pool(out.keys, out.features, 8)) give for the notebook's sweep?",
             _voxels_at_3_2_m, hint="a 3.2 m cell is 8 x 8 base cells of 0.4 m in x and y, "
             "every height bin kept apart"),
    Exercise("06.3", "How many of the pedestrian's kept map tokens (motion-aware search, 120 "
             "tokens) are fine 10-point polylines?", _fine_tokens_of_the_pedestrian,
             hint="granularity index 0 is the 10-point one"),
    Exercise("10.3", "From which current speed (m/s) on does a 2.5 m lateral error at 8 s "
             "count as a hit?", _speed_for_a_lateral_hit, kind="number", tolerance=0.05,
             hint="the 8 s lateral threshold is 3 m times the speed scale"),
    Exercise("10.4", "Does mAP change when the scores are rescaled per object type instead of "
             "per agent? (True or False)", _map_changes_with_per_type_scaling,
             kind="yes/no", hint="a bucket holds one object type only"),
    Exercise("12.2", "How many vehicles of the 16 sample-town scenes are in the construction "
             "subset with NEAR_WORKS = 30 m?", _vehicles_within_30_m_of_cones,
             hint="count agents, not scenes"),
)}


def describe(exercise: str) -> str:
    """The question of a checkable exercise."""
    return _get(exercise).question


def _get(exercise: str) -> Exercise:
    if exercise not in EXERCISES:
        raise KeyError(f"no check for exercise {exercise!r}; checkable ones: "
                       f"{', '.join(sorted(EXERCISES))}")
    return EXERCISES[exercise]


def verdict(exercise: str, answer) -> tuple[bool, str]:
    """(right?, the message ``check`` prints)."""
    e = _get(exercise)
    expected = e.answer()
    if e.kind == "yes/no":
        if not isinstance(answer, (bool, np.bool_)):
            return False, f"{e.id}: answer True or False, not {answer!r}"
        right = bool(answer) == expected
    else:
        try:
            value = float(answer)
        except (TypeError, ValueError):
            return False, f"{e.id}: answer a number, not {answer!r}"
        if e.kind == "count" and value != int(value):
            return False, f"{e.id}: answer a whole number, not {answer!r}"
        right = abs(value - float(expected)) <= e.tolerance
        if not right:
            side = "too high" if value > expected else "too low"
            return False, f"{e.id}: not yet ({side}); hint: {e.hint}"
    return (True, f"{e.id}: right") if right else (False, f"{e.id}: not yet; hint: {e.hint}")


def check(exercise: str, answer) -> bool:
    """Print whether ``answer`` is right for ``exercise`` (e.g. "04.1"), with a hint if not."""
    right, message = verdict(exercise, answer)
    print(message)
    return right
