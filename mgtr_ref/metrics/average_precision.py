"""Average precision of scored predictions, pooled per bucket, exactly as the Waymo evaluator.

Every scored prediction becomes a *sample* ``(confidence, is_true_positive)`` in the bucket of its
(object type, horizon, trajectory type); each ground truth that was measured adds one to the
bucket's ``num_gt``. Per bucket (spec section 5.4):

1. sort samples by confidence, highest first; among equal confidences false positives first;
2. precision-recall points in float32: ``precision_i = tp_i / (i + 1)``,
   ``recall_i = tp_i / num_gt``;
3. VOC all-points AP with a right-to-left max-precision envelope. The envelope's corners are
   the last point and every point whose precision is *strictly* higher than all points after it,
   ``h_0 < h_1 < ... < h_m``; then

   .. math:: AP = r_{h_0} p_{h_0} + \\sum_{j=1}^{m} p_{h_j} (r_{h_j} - r_{h_{j-1}})

   with each term rounded to float32 and the sum kept in double.

Everything is vectorised over all samples of all buckets at once: one sort, segmented cumulative
sums, and a segmented running maximum on integer ranks (a float32 >= 0 orders as its bits
read as an int32: exact, unlike adding float offsets). A bootstrap draw, which repeats samples,
reuses the order of the samples sorted once (``pr_order``).

Taught in notebook 10 (``notebooks/10_metrics.ipynb``).

Deviations from the paper: none.
"""
from __future__ import annotations

import numpy as np


def _segment_starts(keys: np.ndarray) -> np.ndarray:
    """(S,) sorted keys -> (S,) index of the first sample of each sample's segment."""
    new = np.r_[True, keys[1:] != keys[:-1]]
    return np.maximum.accumulate(np.where(new, np.arange(keys.size), 0))


def pr_order(keys, confidence, is_tp) -> np.ndarray:
    """(S,) the permutation that puts samples in PR order: by key, then confidence
    descending, false positives first on ties."""
    return np.lexsort((is_tp, -np.asarray(confidence, np.float64), keys))


def precision_recall(keys, confidence, is_tp, num_gt_per_key, order=None):
    """Sort samples into PR order and return them with their float32 precision and recall.

    Args:
        keys: (S,) int bucket of each sample.  confidence: (S,) float.  is_tp: (S,) bool.
        num_gt_per_key: (num_keys,) int ground truths per bucket.
        order: ``pr_order`` of the samples where the caller has it (a bootstrap draw repeats
            samples already sorted: its order is theirs, each repeated in place).
    Returns:
        keys, precision, recall: (S,) arrays in PR order (by key, then confidence descending,
        false positives first on ties).
    """
    if order is None:
        order = pr_order(keys, confidence, is_tp)
    keys, is_tp = keys[order], is_tp[order]
    start = _segment_starts(keys)
    tp_total = np.cumsum(is_tp)
    tp = tp_total - (tp_total[start] - is_tp[start])                 # (S,) running TP in segment
    rank = np.arange(keys.size) - start                              # (S,) position in segment
    precision = tp.astype(np.float32) / (rank + 1).astype(np.float32)
    recall = tp.astype(np.float32) / np.asarray(num_gt_per_key)[keys].astype(np.float32)
    return keys, precision, recall


def _envelope_corners(keys: np.ndarray, precision: np.ndarray) -> np.ndarray:
    """(S,) bool: last point of its segment, or precision strictly above every later point."""
    # Exact integer ranks: a float32 >= 0 (a precision) orders as its bits read as an int32.
    level = np.ascontiguousarray(precision, np.float32).view(np.int32).astype(np.int64) + 1
    stride = level.max(initial=0) + 1
    # Segmented running maximum from the right: offset each segment so that later segments
    # (visited first when reversed) can never exceed earlier ones.
    rev_keys, rev_level = keys[::-1], level[::-1]
    segment = np.cumsum(np.r_[True, rev_keys[1:] != rev_keys[:-1]])  # (S,) 1, 2, ... reversed
    running = np.maximum.accumulate(rev_level + segment * stride) - segment * stride
    later_max = np.r_[0, running[:-1]]                               # max over strictly later
    later_max[np.r_[True, rev_keys[1:] != rev_keys[:-1]]] = 0        # nothing later in segment
    return (rev_level > later_max)[::-1]


def average_precision(keys, confidence, is_tp, num_gt_per_key, order=None) -> np.ndarray:
    """AP of every bucket (spec 5.4): (num_keys,) float64; buckets without samples give 0.

    Arguments as for ``precision_recall``; ``keys`` are ints in ``[0, len(num_gt_per_key))``.
    """
    num_keys = len(num_gt_per_key)
    if len(keys) == 0:
        return np.zeros(num_keys)
    keys, precision, recall = precision_recall(np.asarray(keys), confidence,
                                               np.asarray(is_tp, bool), num_gt_per_key, order)
    corner = np.flatnonzero(_envelope_corners(keys, precision))     # (H,) h_0 < h_1 < ...
    c_keys, c_p, c_r = keys[corner], precision[corner], recall[corner]
    first = np.r_[True, c_keys[1:] != c_keys[:-1]]                   # h_0 of each bucket
    prev_r = np.r_[np.float32(0), c_r[:-1]]
    # Term of corner h_j: p * (r - r_prev); for h_0 it is r * p (i.e. r_prev = 0).
    width = np.where(first, c_r, (c_r - prev_r).astype(np.float32)).astype(np.float32)
    terms = (c_p * width).astype(np.float32).astype(np.float64)
    return np.bincount(c_keys, weights=terms, minlength=num_keys)


def bucket_has_samples(keys, num_keys: int) -> np.ndarray:
    """(num_keys,) bool: the bucket received at least one sample (so it enters the mean)."""
    return np.bincount(np.asarray(keys, np.int64), minlength=num_keys) > 0
