"""minADE, minFDE, miss rate, overlap rate, mAP and soft mAP, as the official Waymo evaluator.

The paper evaluates with the official WOMD motion metrics ("with mAP as the major evaluation
metric", Sec. IV-A). This module re-derives them in NumPy from the specification in
``book/womd_metrics.md`` (sections 2-7) and is tested against the official op
on golden fixtures (``tests/fixtures/metrics``). Notation: ``G`` prediction groups (one per agent
to predict), ``K`` joint predictions per group (at most 6 are scored), ``N`` agents per group
(1 for single-agent prediction), ``S`` = 16 prediction steps at 2 Hz, ``s`` a measurement step
(5, 9, 15 for 3, 5, 8 s), ``ts(i) = 5 (i + 1) + 10`` the 10 Hz track index of step ``i``.

.. math::
    \\mathrm{ADE}_k = \\operatorname{mean}_{i \\le s,\\ \\mathrm{valid}}
        \\lVert \\hat y_{k,i} - y_{ts(i)} \\rVert,
    \\qquad \\mathrm{minADE} = \\min_k \\mathrm{ADE}_k,
    \\qquad \\mathrm{minFDE} = \\min_k \\lVert \\hat y_{k,s} - y_{ts(s)} \\rVert

A prediction *matches* when its endpoint error, rotated into the ground truth's heading frame at
``ts(s)``, lies within ``(lon, lat) <= scale(v) * (lon_thr, lat_thr)``, where ``scale`` grows
linearly from 0.5 at 1.4 m/s to 1 at 11 m/s of current speed. Miss rate: groups with no
matching prediction. mAP: average precision over trajectory-type buckets, where only the
highest-scored match of a group is a true positive (soft mAP ignores the other matches instead
of counting them as false positives). Overlap rate: the most likely prediction's box intersects
another object's ground-truth box at some step up to ``s``.

Every statistic is pooled over all groups of all scenarios (no per-scenario means). A type with
no groups reports -1, as the op does.

Taught in notebook 10 (``notebooks/10_metrics.ipynb``).

Deviations from the paper: none.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from mgtr_ref.metrics.average_precision import average_precision, bucket_has_samples, pr_order
from mgtr_ref.metrics.config import (CHALLENGE, NUM_TRAJECTORY_TYPES, REPORTED_TYPES,
                                     TYPE_PRIORITY, MetricsConfig, TrajectoryType)
from mgtr_ref.metrics.inputs import MetricsInputs
from mgtr_ref.metrics.overlap_rate import overlap_per_step
from mgtr_ref.metrics.result import MotionMetrics
from mgtr_ref.metrics.trajectory_types import (NO_TYPE, TRAJECTORY_PRIORITY,
                                               classify_trajectories)

@dataclass(frozen=True)
class Groups:
    """The prediction groups of a batch, flattened (spec section 2)."""

    row: np.ndarray        # (G,) batch row (scenario) of each group
    trajectory: np.ndarray  # (G, K', N, 16, 2) float64, the first K' = min(K, 6) predictions
    score: np.ndarray      # (G, K) float64 raw scores, all K (overlap normalises by their sum)
    member: np.ndarray     # (G, N) bool member present
    column: np.ndarray     # (G, N) agent column of each member (0 where absent)
    object_type: np.ndarray  # (G,) group object type (highest-priority member type)


def flatten_groups(inputs: MetricsInputs, config: MetricsConfig = CHALLENGE) -> Groups:
    """One entry per group that has a member; members resolved to agent columns (spec 2)."""
    mask = inputs.prediction_ground_truth_indices_mask                     # (B, M, N)
    row, slot = np.nonzero(mask.any(-1))                                   # (G,), (G,)
    member = mask[row, slot]                                               # (G, N)
    column = inputs.prediction_ground_truth_indices[row, slot]             # (G, N)
    # Quirk of the op: a member pointing at an agent with no valid step is looked up under a
    # missing key, which defaults to track 0, the row's first agent that has a valid step.
    has_track = inputs.ground_truth_is_valid.any(-1)                       # (B, A)
    first_track = np.argmax(has_track, 1)                                  # (B,)
    column = np.where(has_track[row[:, None], column], column, first_track[row][:, None])
    column = np.where(member, column, 0)
    types = inputs.object_type[row[:, None], column]                       # (G, N)
    priority = np.where(member, TYPE_PRIORITY[types], -1)
    group_type = np.take_along_axis(types, np.argmax(priority, 1)[:, None], 1)[:, 0]
    k_scored = min(inputs.prediction_score.shape[2], config.max_predictions)
    return Groups(row=row, trajectory=inputs.prediction_trajectory[row, slot, :k_scored]
                  .astype(np.float64), score=inputs.prediction_score[row, slot].astype(np.float64),
                  member=member, column=column, object_type=group_type)


def _member_ground_truth(inputs: MetricsInputs, groups: Groups, config: MetricsConfig):
    """Ground truth of each member at the 2 Hz steps: states (G, N, 16, 7) f32, valid (G, N, 16)."""
    ts = config.track_indices()                                            # (16,)
    rows, cols = groups.row[:, None], groups.column                        # (G, 1), (G, N)
    states = inputs.ground_truth_trajectory[rows, cols][:, :, ts]          # (G, N, 16, 7)
    valid = inputs.ground_truth_is_valid[rows, cols][:, :, ts] | ~groups.member[..., None]
    return states, valid


def _displacement_metrics(dist, valid, member, steps):
    """Per step s: minADE and minFDE samples of each group, NaN where undefined.

    dist (G, K', N, 16) float64, valid (G, N, 16) bool -> two (G, 3) arrays."""
    n_members = member.sum(-1)[:, None]                                    # (G, 1)
    ade, fde = [], []
    for s in steps:  # the three horizons
        v = valid[..., : s + 1]                                            # (G, N, s+1)
        count = v.sum(-1)                                                  # (G, N)
        per_agent = (dist[..., : s + 1] * v[:, None]).sum(-1) / np.maximum(count, 1)[:, None]
        joint = (per_agent * member[:, None]).sum(-1) / n_members          # (G, K')
        ade.append(np.where((count > 0).all(-1), joint.min(-1), np.nan))
        joint_f = (dist[..., s] * member[:, None]).sum(-1) / n_members     # (G, K')
        fde.append(np.where(valid[..., s].all(-1), joint_f.min(-1), np.nan))
    return np.stack(ade, 1), np.stack(fde, 1)


def _speed_scale(speed: np.ndarray, config: MetricsConfig) -> np.ndarray:
    """Miss-box scale from the current speed (spec section 4, step 3): 0.5 ... 1.0."""
    lo, hi = config.speed_lower_bound, config.speed_upper_bound
    fraction = (speed.astype(np.float64) - lo) / (hi - lo)
    lower, upper = config.speed_scale_lower, config.speed_scale_upper
    ramp = lower + (upper - lower) * fraction
    return np.where(speed < np.float32(lo), config.speed_scale_lower,
                    np.where(speed > np.float32(hi), config.speed_scale_upper, ramp))


def _matches(trajectory, states, scale, member, config: MetricsConfig) -> np.ndarray:
    """(G, K', 3) bool: joint prediction k matches at each measurement step (spec 4)."""
    steps = list(config.measurement_steps)
    error = trajectory[..., steps, :] - states[:, None, :, steps, :2]     # (G, K', N, 3, 2)
    heading = states[:, None, :, steps, 4].astype(np.float64)             # (G, 1, N, 3)
    cos_h, sin_h = np.cos(heading), np.sin(heading)
    lon = error[..., 0] * cos_h + error[..., 1] * sin_h                   # (G, K', N, 3)
    lat = -error[..., 0] * sin_h + error[..., 1] * cos_h
    scale = scale[:, None, :, None]                                        # (G, 1, N, 1)
    hit = ((np.abs(lat) / scale <= np.array(config.lateral_miss_thresholds))
           & (np.abs(lon) / scale <= np.array(config.longitudinal_miss_thresholds)))
    return (hit | ~member[:, None, :, None]).all(2)                        # (G, K', 3)


def _bucket_of_groups(inputs: MetricsInputs, groups: Groups, config: MetricsConfig):
    """(G,) trajectory-type bucket of each group (spec 5.2), NO_TYPE where none is known."""
    rows, cols = groups.row[:, None], groups.column
    kinds = classify_trajectories(inputs.ground_truth_trajectory[rows, cols],
                                  inputs.ground_truth_is_valid[rows, cols], config)  # (G, N)
    known = groups.member & (kinds != NO_TYPE)
    priority = np.where(known, TRAJECTORY_PRIORITY[np.maximum(kinds, 0)], -1)
    bucket = np.take_along_axis(kinds, np.argmax(priority, 1)[:, None], 1)[:, 0]
    bucket = np.where(known.any(1), bucket, NO_TYPE)
    return np.where(bucket == TrajectoryType.RIGHT_U_TURN, TrajectoryType.RIGHT_TURN, bucket)


def _map_samples(groups, match, measured, bucket, type_index, soft: bool):
    """mAP samples (spec 5.3): keys, confidences, TP flags and groups of the samples, and the
    key and whether it is counted, per group and step (its ground truth).

    match (G, K', 3), measured (G, 3), bucket (G,), type_index (G,) 0..2 or -1."""
    conf = groups.score[:, : match.shape[1]]                               # (G, K')
    order = np.argsort(-conf, axis=1, kind="stable")                      # by confidence
    conf = np.take_along_axis(conf, order, 1)
    match = np.take_along_axis(match, order[..., None], 1)                 # (G, K', 3)
    first_tp = match & (np.cumsum(match, 1) == 1)
    keep = ~match | first_tp if soft else np.ones_like(match)
    ok = measured & ((bucket != NO_TYPE) & (type_index >= 0))[:, None]     # (G, 3)
    key = (type_index[:, None] * 3 + np.arange(3)) * NUM_TRAJECTORY_TYPES + bucket[:, None]
    take = keep & ok[:, None, :]                                           # (G, K', 3)
    g, k, s = np.nonzero(take)
    return MapSamples(key[g, s], conf[g, k], first_tp[g, k, s], g, key, ok)


def prediction_matches(inputs: MetricsInputs, config: MetricsConfig = CHALLENGE):
    """Groups, and which scored prediction matches at each measurement step (spec 4).

    Returns ``(groups, match, measured, states, valid)``: ``match`` (G, K', 3) bool by
    prediction index, ``measured`` (G, 3) bool, all members valid at the step (else the step is
    not scored), and the members' 2 Hz ground truth, states (G, N, 16, 7), valid (G, N, 16)."""
    groups = flatten_groups(inputs, config)
    states, valid = _member_ground_truth(inputs, groups, config)           # (G, N, 16, .)
    # Current speed, in float32, whatever the current state's validity (spec 4, step 3).
    now = inputs.ground_truth_trajectory[groups.row[:, None], groups.column,
                                         config.track_history_samples]     # (G, N, 7)
    speed = np.hypot(now[..., 5], now[..., 6])                             # (G, N) float32
    match = _matches(groups.trajectory, states, _speed_scale(speed, config), groups.member,
                     config)                                               # (G, K', 3)
    return groups, match, valid[..., list(config.measurement_steps)].all(1), states, valid


def _mean_by_type(samples: np.ndarray, type_index: np.ndarray, weight: np.ndarray
                  ) -> np.ndarray:
    """(G, 3) samples (NaN = none), (G,) weights -> (3 types, 3 steps) float64 weighted mean;
    0 where none."""
    out = np.zeros((len(REPORTED_TYPES), samples.shape[1]))
    for t in range(len(REPORTED_TYPES)):  # three object types
        mine, w = samples[type_index == t], weight[type_index == t, None]  # (G_t, 3), (G_t, 1)
        count = (np.isfinite(mine) * w).sum(0)
        total = np.where(np.isfinite(mine), mine * w, 0.0).sum(0)
        out[t] = np.where(count > 0, total / np.maximum(count, 1), 0.0)
    return out


def _mean_average_precision(samples: "MapSamples", weight: np.ndarray) -> np.ndarray:
    """(3 types, 3 steps) mAP: mean AP over the trajectory buckets that have samples (spec 5.4);
    group ``g`` counts ``weight[g]`` times."""
    num_keys = len(REPORTED_TYPES) * 3 * NUM_TRAJECTORY_TYPES
    order = samples.order                            # sorted once, however many draws
    pick = np.repeat(order, weight[samples.group[order]])    # copies side by side: sorted
    keys, conf, is_tp = samples.key[pick], samples.confidence[pick], samples.is_tp[pick]
    num_gt = np.bincount(samples.group_key[samples.group_ok],
                         weights=np.broadcast_to(weight[:, None], samples.group_ok.shape)
                         [samples.group_ok], minlength=num_keys).astype(np.int64)
    ap = average_precision(keys, conf, is_tp, num_gt, order=np.arange(len(pick))
                           ).reshape(3, 3, NUM_TRAJECTORY_TYPES)
    present = bucket_has_samples(keys, num_keys).reshape(ap.shape)
    count = present.sum(-1)
    return np.where(count > 0, (ap * present).sum(-1) / np.maximum(count, 1), 0.0)


@dataclass(frozen=True)
class MapSamples:
    """The mAP samples of every group (spec 5.3), and each group's ground-truth keys."""

    key: np.ndarray         # (S,) bucket: (type, horizon, trajectory type)
    confidence: np.ndarray  # (S,) float64
    is_tp: np.ndarray       # (S,) bool
    group: np.ndarray       # (S,) group of the sample
    group_key: np.ndarray   # (G, 3) bucket of the group's ground truth per step
    group_ok: np.ndarray    # (G, 3) bool: that ground truth is counted

    @functools.cached_property
    def order(self) -> np.ndarray:
        """(S,) the samples' PR order (``pr_order``). A bootstrap draw repeats samples; its
        copies of one sample are equal in every sort key, so the draw is in PR order when
        each sample is repeated in place, and is sorted once for all draws."""
        return pr_order(self.key, self.confidence, self.is_tp)


@dataclass(frozen=True)
class GroupStatistics:
    """What each prediction group contributes to the metrics, before pooling: ``aggregate``
    pools them (every group once, or by weights: a bootstrap over scenarios)."""

    row: np.ndarray         # (G,) batch row (scenario) of each group
    type_index: np.ndarray  # (G,) reported type 0..2, -1 for other types
    samples: dict[str, np.ndarray]  # minADE, minFDE, MissRate, OverlapRate: (G, 3), NaN = none
    map_samples: dict[str, MapSamples]  # mAP, SoftmAP
    config: MetricsConfig


def group_statistics(inputs: MetricsInputs, config: MetricsConfig = CHALLENGE
                     ) -> GroupStatistics:
    """Every group's minADE, minFDE, miss and overlap per horizon and its mAP samples."""
    groups, match, measured, states, valid = prediction_matches(inputs, config)  # (G, K', 3)
    steps = list(config.measurement_steps)
    dist = np.hypot(*np.moveaxis(groups.trajectory - states[:, None, ..., :2], -1, 0))
    min_ade, min_fde = _displacement_metrics(dist, valid, groups.member, steps)  # (G, 3)
    miss = np.where(measured, ~match.any(1), np.nan)                       # (G, 3)
    overlap = np.logical_or.accumulate(overlap_per_step(inputs, groups, config), 1)[:, steps]
    type_values = np.array(list(REPORTED_TYPES.values()))
    in_type = groups.object_type[:, None] == type_values                   # (G, 3)
    type_index = np.where(in_type.any(1), np.argmax(in_type, 1), -1)
    bucket = _bucket_of_groups(inputs, groups, config)
    return GroupStatistics(
        row=groups.row, type_index=type_index,
        samples={"minADE": min_ade, "minFDE": min_fde, "MissRate": miss,
                 "OverlapRate": overlap.astype(np.float64)},
        map_samples={name: _map_samples(groups, match, measured, bucket, type_index, soft)
                     for name, soft in (("mAP", False), ("SoftmAP", True))},
        config=config)


def aggregate(stats: GroupStatistics, weight: np.ndarray | None = None) -> MotionMetrics:
    """Pool the groups' statistics into the six metrics; group ``g`` counts ``weight[g]``
    (a non-negative int) times, once each by default."""
    weight = (np.ones(len(stats.row), np.int64) if weight is None
              else np.asarray(weight, np.int64))
    values = {name: _mean_by_type(s, stats.type_index, weight)
              for name, s in stats.samples.items()}
    for name, samples in stats.map_samples.items():
        values[name] = _mean_average_precision(samples, weight)
    counted = weight[:, None] * (stats.type_index[:, None] == np.arange(len(REPORTED_TYPES)))
    num_groups = counted.sum(0)
    for name in values:
        values[name] = np.where(num_groups[:, None] == 0, -1.0, values[name]).astype(np.float32)
    return MotionMetrics(values=values, num_groups=num_groups, config=stats.config)


def compute_motion_metrics(inputs: MetricsInputs, config: MetricsConfig = CHALLENGE
                           ) -> MotionMetrics:
    """All six metrics per reported object type and horizon (module docstring; spec 2-6).

    Args:
        inputs: checked op inputs (``mgtr_ref.metrics.check_inputs``).
    Returns:
        ``MotionMetrics`` with (3 types, 3 horizons) float32 values, -1 for absent types.
    """
    return aggregate(group_statistics(inputs, config))
