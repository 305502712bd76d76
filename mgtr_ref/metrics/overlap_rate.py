"""Overlap rate: does the most likely predicted trajectory drive through another object?

Per group and measurement step ``s`` (spec section 6): take the prediction with the highest
normalised score ``k* = argmax_k score_k / Σ score`` among the scored ones; place the agent's own
ground-truth box size (at each step) on it, heading along the predicted polyline; the group
overlaps if, at any step ``i <= s``, that box intersects the ground-truth box of any other object
valid at the current step and at ``ts(i)``. Every group adds a sample: ground-truth validity of
the agent itself is not required.

Taught in notebook 10 (``notebooks/10_metrics.ipynb``).

Deviations from the paper: none.
"""
from __future__ import annotations

import numpy as np

from mgtr_ref.metrics.box_overlap import boxes_overlap
from mgtr_ref.metrics.config import CHALLENGE, MetricsConfig

_PAIR_CHUNK = 1 << 19  # candidate box pairs tested at once (bounds memory)


def most_likely_prediction(score: np.ndarray, num_scored: int) -> np.ndarray:
    """(G, K) raw scores -> (G,) index ``k*`` (spec 6, step 2).

    Scores are normalised by their sum over all K; the list of the first ``num_scored`` is
    zero-padded to ``max_predictions`` and the first maximum wins; a zero sum gives 0."""
    total = score.sum(1, keepdims=True)                                  # (G, 1)
    normalised = np.where(total != 0, score[:, :num_scored] / np.where(total != 0, total, 1), 0)
    padded = np.concatenate([normalised, np.zeros((score.shape[0], 6 - num_scored))], 1) \
        if num_scored < 6 else normalised
    return np.where(total[:, 0] != 0, np.argmax(padded, 1), 0)


def polyline_headings(xy: np.ndarray) -> np.ndarray:
    """(..., S, 2) predicted points -> (..., S) heading of the box at each point.

    Ends use their one segment; inner points the mean direction of the two segments around
    them, ``atan2(sin α + sin β, cos α + cos β)``."""
    seg = np.diff(xy, axis=-2)                                           # (..., S-1, 2)
    angle = np.arctan2(seg[..., 1], seg[..., 0])                         # (..., S-1)
    alpha, beta = angle[..., 1:], angle[..., :-1]                        # after, before point
    inner = np.arctan2(np.sin(alpha) + np.sin(beta), np.cos(alpha) + np.cos(beta))
    return np.concatenate([angle[..., :1], inner, angle[..., -1:]], -1)


def overlap_per_step(inputs, groups, config: MetricsConfig = CHALLENGE) -> np.ndarray:
    """(G, 16) bool: the most likely predicted box of some member overlaps another object."""
    ts = config.track_indices()                                          # (16,)
    k_star = most_likely_prediction(groups.score, groups.trajectory.shape[1])
    pred = groups.trajectory[np.arange(len(k_star)), k_star]             # (G, N, 16, 2)
    heading = polyline_headings(pred)                                    # (G, N, 16)
    gt = inputs.ground_truth_trajectory[:, :, ts].astype(np.float64)     # (B, A, 16, 7)
    other_ok = (inputs.ground_truth_is_valid[:, :, ts]
                & inputs.ground_truth_is_valid[:, :, config.track_history_samples, None])
    # Candidate pairs (group, member, step, other agent).
    pair_ok = (groups.member[:, :, None, None]
               & other_ok[groups.row].transpose(0, 2, 1)[:, None]        # (G, 1, 16, A)
               & (np.arange(gt.shape[1]) != groups.column[:, :, None, None]))
    g, n, i, o = np.nonzero(pair_ok)
    hit = np.zeros(len(g), bool)
    for lo in range(0, len(g), _PAIR_CHUNK):  # chunks of pairs, to bound memory
        sl = slice(lo, lo + _PAIR_CHUNK)
        gs, ns, is_, os_ = g[sl], n[sl], i[sl], o[sl]
        own = gt[groups.row[gs], groups.column[gs, ns], is_]            # (E, 7) own size at ts(i)
        predicted = np.stack([pred[gs, ns, is_, 0], pred[gs, ns, is_, 1], own[:, 2], own[:, 3],
                              heading[gs, ns, is_]], -1)                 # (E, 5)
        other = gt[groups.row[gs], os_, is_][:, :5]                      # (E, 5)
        hit[sl] = boxes_overlap(predicted, other)
    result = np.zeros((len(k_star), len(ts)), bool)
    result[g[hit], i[hit]] = True
    return result
