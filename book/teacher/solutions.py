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


# --- implement-it exercises (``mgtr_ref.implement``): worked functions --------------------

def masked_max(x, mask):
    """03.i1. Fill the masked points with -inf, take the max, and zero the empty polylines
    (their max would be -inf; ``torch.where`` keeps the gradient of the others)."""
    import torch

    filled = x.masked_fill(~mask[..., None], float("-inf")).amax(-2)
    return torch.where(mask.any(-1)[..., None], filled, torch.zeros_like(filled))


def to_agent_frame(points, origin, heading):
    """03.i2. Subtract the origin, then rotate by minus the heading in the ground plane."""
    d = np.asarray(points, np.float64) - origin
    c, s = np.cos(heading), np.sin(heading)
    x = c * d[..., 0] + s * d[..., 1]
    y = -s * d[..., 0] + c * d[..., 1]
    return np.stack([x, y, d[..., 2]], -1).astype(np.float32)


def pool(keys, features, factor):
    """05.i1. Floor-divide x and y by the factor (height bins kept), then average the rows of
    each new key; ``np.unique`` gives every row its group."""
    coarse = np.floor_divide(keys, [factor, factor, 1])
    uniq, group = np.unique(coarse, axis=0, return_inverse=True)
    group = group.reshape(-1)
    sums = np.zeros((len(uniq), features.shape[1]))
    np.add.at(sums, group, features.astype(np.float64))
    counts = np.bincount(group, minlength=len(uniq))[:, None]
    return uniq, (sums / counts).astype(np.float32)


def search_centre(position, heading, velocity, config):
    """06.i1. The offset (ahead, left) turned into the world by the heading, or τ v."""
    if config.context_search == "fixed_offset":
        ahead, left = config.fixed_offset
        c, s = np.cos(heading), np.sin(heading)
        return np.asarray(position[:2]) + np.array([c * ahead - s * left, s * ahead + c * left])
    return np.asarray(position[:2]) + config.search_horizon * np.asarray(velocity[:2])


def nearest_tokens(token_xy, centre, count):
    """06.i2. Sort every distance (stable), keep the first ``count``."""
    d = np.linalg.norm(np.asarray(token_xy) - centre, axis=-1)
    return np.argsort(d, kind="stable")[:count].astype(np.int64)


def masked_softmax(scores, valid):
    """07.i1. Subtract each row's max over its allowed keys, exponentiate, zero the masked
    ones and divide by the row's sum (1 where the row has no allowed key)."""
    import torch

    peak = scores.masked_fill(~valid, float("-inf")).amax(-1, keepdim=True)
    peak = torch.where(torch.isfinite(peak), peak, torch.zeros_like(peak))
    e = torch.exp(scores - peak) * valid
    total = e.sum(-1, keepdim=True)
    return e / torch.where(total > 0, total, torch.ones_like(total))


def knn_attention_head(q, k, v, index, valid):
    """07.i2. Gather each token's neighbours, score them, masked softmax, weighted sum."""
    import math

    keys, values = k[index], v[index]                                   # (N, K, d)
    scores = (q[:, None] * keys).sum(-1) / math.sqrt(q.shape[-1])         # (N, K)
    weights = masked_softmax(scores, valid)
    return (weights[..., None] * values).sum(1)


def sine_encoding(xy, dim):
    """07.i3. One frequency per pair of channels, sines at even and cosines at odd ones."""
    import math

    import torch

    half = dim // 2
    j = torch.arange(half)
    wave = 10000.0 ** (2 * (j // 2) / half)                              # (half,)
    parts = []
    for axis in (1, 0):                                                  # y first, then x
        a = xy[..., axis, None] * 2 * math.pi / wave
        parts.append(torch.where(j % 2 == 0, torch.sin(a), torch.cos(a)))
    return torch.cat(parts, -1)


def gmm_nll(params, target, mask):
    """09.i1. The bivariate normal's log-density written out, parameters clipped first."""
    import math

    ls = params[..., 2:4].clamp(-1.609, 5.0)
    rho = params[..., 4].clamp(-0.5, 0.5)
    z = (target - params[..., :2]) / ls.exp()
    q = (z[..., 0] ** 2 + z[..., 1] ** 2 - 2 * rho * z[..., 0] * z[..., 1]) / (1 - rho ** 2)
    nll = math.log(2 * math.pi) + ls.sum(-1) + 0.5 * (1 - rho ** 2).log() + 0.5 * q
    return (nll * mask).sum(-1)


def nearest_goal(goals, future, mask):
    """09.i2. The last valid step of each sample, then the goal at the smallest distance."""
    import torch

    steps = torch.arange(mask.shape[1]).expand_as(mask)
    last = torch.where(mask, steps, torch.zeros_like(steps)).amax(1)     # (B,)
    end = future[torch.arange(len(last)), last, :2]                      # (B, 2)
    return ((goals - end[:, None]) ** 2).sum(-1).argmin(1)


def nms(probs, endpoints, threshold, num_modes):
    """09.i3. Per sample, a plain loop over the modes by probability."""
    import torch

    out = []
    for p, e, r in zip(probs, endpoints, threshold, strict=True):
        order = torch.argsort(p, descending=True, stable=True).tolist()
        picked = []
        for i in order:
            if len(picked) < num_modes and all(float((e[i] - e[j]).norm()) > r
                                               for j in picked):
                picked.append(i)
        for i in order:                                   # too few survived: fill by probability
            if len(picked) < num_modes and i not in picked:
                picked.append(i)
        out.append(picked)
    return torch.tensor(out)


def average_precision(confidence, is_tp, num_gt):
    """10.i1. Precision and recall down the sorted list; the envelope keeps a point if its
    precision beats every later one (and the last); sum p · (r - r_prev) over those."""
    order = np.lexsort((np.asarray(is_tp, int), -np.asarray(confidence, np.float64)))
    tp = np.cumsum(np.asarray(is_tp, bool)[order])
    precision = (tp / np.arange(1, len(tp) + 1)).astype(np.float32)
    recall = (tp / num_gt).astype(np.float32)
    total, previous_recall = 0.0, 0.0
    for i in range(len(precision)):
        if i == len(precision) - 1 or precision[i] > precision[i + 1:].max():
            total += float(np.float32(precision[i] * np.float32(recall[i] - previous_recall)))
            previous_recall = recall[i]
    return total


IMPLEMENTATIONS = {"03.i1": masked_max, "03.i2": to_agent_frame, "05.i1": pool,
                   "06.i1": search_centre, "06.i2": nearest_tokens, "07.i1": masked_softmax,
                   "07.i2": knn_attention_head, "07.i3": sine_encoding, "09.i1": gmm_nll,
                   "09.i2": nearest_goal, "09.i3": nms, "10.i1": average_precision}

if __name__ == "__main__":
    from mgtr_ref.exercises import check
    from mgtr_ref.implement import check_code

    for name, solve in SOLUTIONS.items():
        answer = solve()
        print(f"{name}: {answer!r}", end="  ")
        check(name, answer)
    for name, function in IMPLEMENTATIONS.items():
        check_code(name, function)
