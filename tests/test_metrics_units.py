"""Hand-computed cases and invariances of the metrics (the official-op parity is elsewhere)."""
import numpy as np
import pytest

from mgtr_ref.metrics import (CHALLENGE, MetricsInputError, TrajectoryType, check_inputs,
                              classify_trajectories, compute_motion_metrics)
from mgtr_ref.metrics.average_precision import average_precision
from mgtr_ref.metrics.box_overlap import boxes_overlap, intersection_area
from mgtr_ref.metrics.motion_metrics import _speed_scale
from mgtr_ref.metrics.synthetic import random_inputs

TS = CHALLENGE.track_indices()


def straight_track(speed=10.0, y=0.0, heading=0.0, steps=91):
    """(91, 7) constant-velocity track along ``heading``."""
    t = np.arange(steps) * 0.1
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([speed * t * c, y + speed * t * s, np.full(steps, 4.5), np.full(steps, 2.0),
                     np.full(steps, heading), np.full(steps, speed * c),
                     np.full(steps, speed * s)], -1).astype(np.float32)


def single_agent_inputs(gt, pred, score, types=None):
    """gt (A, 91, 7), pred (A, K, 16, 2), score (A, K) -> op inputs, one group per agent."""
    a = len(gt)
    return check_inputs({
        "prediction_trajectory": pred[None, :, :, None], "prediction_score": score[None],
        "ground_truth_trajectory": gt[None], "ground_truth_is_valid": np.ones((1, a, 91), bool),
        "object_type": np.array([types or [1] * a]),
        "prediction_ground_truth_indices": np.arange(a)[None, :, None],
        "prediction_ground_truth_indices_mask": np.ones((1, a, 1), bool)})


def test_hand_computed_single_vehicle():
    gt = straight_track(10.0)[None]                                   # one vehicle, 10 m/s
    pred = np.repeat(gt[:, None, TS, :2], 2, 1)                       # (1, 2, 16, 2)
    pred[0, 0, :, 1] += 0.5                                           # 0.5 m to the left
    pred[0, 1, :, 1] += 1.0                                           # 1.0 m to the left
    r = compute_motion_metrics(single_agent_inputs(gt, pred, np.array([[0.3, 0.7]])))
    np.testing.assert_allclose(r.values["minADE"][0], 0.5, atol=1e-6)
    np.testing.assert_allclose(r.values["minFDE"][0], 0.5, atol=1e-6)
    # Scale at 10 m/s: 0.5 + 0.5 * (10 - 1.4) / 9.6 = 0.948; lateral thresholds 1.0, 1.8, 3.0.
    assert r.values["MissRate"][0].tolist() == [0.0, 0.0, 0.0]
    # Mode 1 (score 0.7) matches only from 5 s on. At 3 s it ranks first as a false positive
    # before the true positive mode 0: precision (0, 1/2), AP = 1/2. Later it is the TP: AP = 1.
    assert r.values["mAP"][0].tolist() == [0.5, 1.0, 1.0]
    assert r.values["mAP"][1].tolist() == [-1.0, -1.0, -1.0]          # no pedestrians
    np.testing.assert_allclose(r.average("mAP"), 2.5 / 3)            # -1 rows are skipped


def test_miss_box_shrinks_with_speed():
    np.testing.assert_allclose(_speed_scale(np.float32([0.0, 1.0, 6.2, 11.0, 30.0]), CHALLENGE),
                               [0.5, 0.5, 0.75, 1.0, 1.0], atol=1e-6)
    for speed, missed in ((10.0, 0.0), (1.0, 1.0)):                   # 0.8 m lateral error
        gt = straight_track(speed)[None]
        pred = gt[:, None, TS, :2].copy()
        pred[..., 1] += 0.8
        r = compute_motion_metrics(single_agent_inputs(gt, pred, np.ones((1, 1))))
        assert r.values["MissRate"][0, 0] == missed                   # 3 s: lateral thr 1.0


def test_average_precision_by_hand():
    # (0.9 TP), (0.8 FP), (0.7 TP), 3 ground truths: AP = 1/3 * 1 + 2/3 * (2/3 - 1/3) = 5/9.
    ap = average_precision(np.zeros(3, int), [0.9, 0.8, 0.7], [True, False, True], [3])
    np.testing.assert_allclose(ap, [5 / 9], rtol=1e-6)
    # Equal confidences: the false positive ranks first, so AP = 0.5, not 1.
    ap = average_precision(np.zeros(2, int), [0.5, 0.5], [True, False], [1])
    np.testing.assert_allclose(ap, [0.5])
    # Buckets are independent: bucket 1 has (0.9 TP, 0.7 FP) of 2 ground truths, AP = 1/2.
    ap = average_precision(np.array([1, 0, 1]), [0.9, 0.8, 0.7], [True, True, False], [1, 2])
    np.testing.assert_allclose(ap, [1.0, 0.5])


def test_soft_map_ignores_a_second_match():
    gt = np.stack([straight_track(10.0), straight_track(10.0, y=30.0)])   # both STRAIGHT
    pred = np.repeat(gt[:, None, TS, :2], 2, 1)
    pred[1, 1] += 50.0                                                # agent 1: one match only
    score = np.array([[0.9, 0.8], [0.7, 0.1]])
    r = compute_motion_metrics(single_agent_inputs(gt, pred, score))
    # mAP samples (0.9 T, 0.8 F duplicate, 0.7 T, 0.1 F): AP = 0.5 + 2/3 * 0.5 = 0.8333.
    np.testing.assert_allclose(r.values["mAP"][0], 5 / 6, atol=1e-6)
    np.testing.assert_allclose(r.values["SoftmAP"][0], 1.0)          # duplicate dropped


def test_trajectory_types_by_hand():
    t = TrajectoryType
    left = straight_track(8.0)
    yaw = np.clip(np.arange(91) - 10, 0, None) * 0.1 * 0.2            # turning left after now
    left[:, 4] = yaw
    left[:, 0] = np.cumsum(8 * np.cos(yaw)) * 0.1
    left[:, 1] = np.cumsum(8 * np.sin(yaw)) * 0.1
    u_turn = left.copy()
    u_turn[:, 4] = yaw * 2.2
    u_turn[:, 0] = np.cumsum(8 * np.cos(yaw * 2.2)) * 0.1
    u_turn[:, 1] = np.cumsum(8 * np.sin(yaw * 2.2)) * 0.1
    still = straight_track(0.0)
    tracks = np.stack([straight_track(10.0), left, u_turn, still, still])
    valid = np.ones((5, 91), bool)
    valid[4, 10] = False                                              # no current state
    kinds = classify_trajectories(tracks, valid)
    assert kinds.tolist() == [t.STRAIGHT, t.LEFT_TURN, t.LEFT_U_TURN, t.STATIONARY, -1]
    mirrored = tracks.copy()
    mirrored[:, :, [1, 4, 6]] *= -1                                   # mirror: left <-> right
    assert classify_trajectories(mirrored, valid)[:3].tolist() == [t.STRAIGHT, t.RIGHT_TURN,
                                                                  t.RIGHT_U_TURN]


def test_box_intersection_areas():
    p = np.array([[0, 0, 2, 2, 0], [0, 0, 2, 2, 0], [0, 0, 2, 2, np.pi / 4], [0, 0, 0, 2, 0]],
                 float)
    q = np.array([[1, 1, 2, 2, 0], [2, 0, 2, 2, 0], [0, 0, 2, 2, 0], [0, 0, 2, 2, 0]], float)
    np.testing.assert_allclose(intersection_area(p, q), [1.0, 0.0, 8 * (np.sqrt(2) - 1), 0.0],
                               atol=1e-12)
    # Touching (shared edge) and degenerate boxes do not overlap; rotating both changes nothing.
    assert boxes_overlap(p, q).tolist() == [True, False, True, False]
    rot = np.array([[np.cos(0.7), -np.sin(0.7)], [np.sin(0.7), np.cos(0.7)]])
    p2, q2 = p.copy(), q.copy()
    p2[:, :2], q2[:, :2] = p[:, :2] @ rot.T, q[:, :2] @ rot.T
    p2[:, 4] += 0.7
    q2[:, 4] += 0.7
    np.testing.assert_allclose(intersection_area(p2, q2), intersection_area(p, q), atol=1e-9)


def test_overlap_rate_counts_driving_through_another_agent():
    gt = np.stack([straight_track(10.0), straight_track(0.0, y=0.0)])
    gt[1, :, 0] = 80.0                       # a parked car ahead, reached 7 s after now
    pred = gt[:, None, TS, :2].copy()        # perfect predictions, that drive through it
    r = compute_motion_metrics(single_agent_inputs(gt, pred, np.ones((2, 1))))
    # Both groups overlap (the mover's box with the parked car's and vice versa), only at 8 s.
    assert r.values["OverlapRate"][0].tolist() == [0.0, 0.0, 1.0]


def test_pooled_metrics_do_not_depend_on_scenario_order():
    arrays = random_inputs(np.random.default_rng(3), batch=4, agents=6)
    flipped = {k: v[::-1].copy() for k, v in arrays.items()}
    a = compute_motion_metrics(check_inputs(arrays)).values
    b = compute_motion_metrics(check_inputs(flipped)).values
    for name in a:
        np.testing.assert_allclose(a[name], b[name], atol=1e-6)


@pytest.mark.parametrize("change, message", [
    (lambda a: a.update(prediction_trajectory=a["prediction_trajectory"][..., :15, :]),
     "prediction_trajectory: shape"),
    (lambda a: a["prediction_trajectory"].__setitem__((0, 1, 2, 0, 3, 0), np.nan),
     r"prediction_trajectory: value at index \(0, 1, 2, 0, 3, 0\) is not finite"),
    (lambda a: a["prediction_score"].__setitem__((0, 0, 0), np.inf), "prediction_score"),
    (lambda a: a["object_type"].__setitem__((0, 2), 7), "not a WOMD ObjectType"),
    (lambda a: a["prediction_ground_truth_indices"].__setitem__((0, 0, 0), 99), r"\[0, A\)"),
    (lambda a: a.update(object_id=np.zeros_like(a["object_type"])), "ids repeat"),
    (lambda a: a.pop("ground_truth_is_valid"), "ground_truth_is_valid: missing"),
])
def test_bad_inputs_are_named(change, message):
    arrays = random_inputs(np.random.default_rng(0), batch=2, agents=4)
    change(arrays)
    with pytest.raises(MetricsInputError, match=message):
        check_inputs(arrays, "case.npz")
