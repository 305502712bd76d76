"""Do two oriented boxes overlap? Exact convex-polygon intersection, vectorised over pairs.

The overlap rate asks whether a predicted box (the agent's size, placed on its most likely
trajectory) intersects the ground-truth box of any other object. The evaluator intersects the
two rectangles as convex polygons and counts an overlap when the intersection area is
positive; areas with ``|2 * area| <= 1e-10`` are treated as zero (``math/polygon2d.cc``), so boxes
that only touch do not overlap (spec section 6).

We clip box ``P`` by the four half-planes of box ``Q`` (Sutherland-Hodgman) for all pairs at
once, with a fixed capacity of 8 vertices (a rectangle clipped by a rectangle has at most 8),
then take the shoelace area. A cheap centre-distance test skips pairs that cannot touch.

Taught in notebook 10 (``notebooks/10_metrics.ipynb``).

Deviations from the paper: none. A box with a negative length or width (tf.Example files store
-1 for invalid states) is treated like one with the absolute size, as the evaluator's corner
formula does.
"""
from __future__ import annotations

import numpy as np

AREA_EPSILON = 1e-10  # |2 * area| at or below this is zero (polygon2d.cc)
_CAPACITY = 8         # vertices a rectangle-rectangle intersection can have


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """(E, 5) boxes ``(x, y, length, width, heading)`` -> (E, 4, 2) corners, counter-clockwise."""
    x, y, length, width, heading = np.moveaxis(np.asarray(boxes, np.float64), -1, 0)
    cos_h, sin_h = np.cos(heading), np.sin(heading)
    hl, hw = np.abs(length) / 2, np.abs(width) / 2
    signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], np.float64)  # (4, 2) (along, across)
    along = signs[:, 0] * hl[:, None]                                   # (E, 4)
    across = signs[:, 1] * hw[:, None]                                  # (E, 4)
    cx = x[:, None] + along * cos_h[:, None] - across * sin_h[:, None]  # (E, 4)
    cy = y[:, None] + along * sin_h[:, None] + across * cos_h[:, None]  # (E, 4)
    return np.stack([cx, cy], -1)


def _clip_half_plane(poly: np.ndarray, count: np.ndarray, a: np.ndarray, b: np.ndarray):
    """Keep the part of each polygon left of the directed edge a -> b (Sutherland-Hodgman).

    Args: poly (E, 8, 2), count (E,) vertices in use, a and b (E, 2). Returns (poly, count).
    """
    e = poly.shape[0]
    idx = np.arange(_CAPACITY)
    nxt_idx = np.where(idx[None] + 1 < count[:, None], idx[None] + 1, 0)          # (E, 8)
    cur = poly                                                                    # (E, 8, 2)
    nxt = np.take_along_axis(poly, nxt_idx[..., None], 1)                         # (E, 8, 2)
    edge = (b - a)[:, None, :]                                                    # (E, 1, 2)

    def side(p):  # > 0 left of the edge (inside), (E, 8)
        rel = p - a[:, None, :]
        return edge[..., 0] * rel[..., 1] - edge[..., 1] * rel[..., 0]

    s_cur, s_nxt = side(cur), side(nxt)
    used = idx[None] < count[:, None]                                             # (E, 8)
    inside_cur, inside_nxt = (s_cur >= 0) & used, (s_nxt >= 0) & used
    crosses = used & (inside_cur != inside_nxt)
    t = s_cur / np.where(crosses, s_cur - s_nxt, 1.0)                             # (E, 8)
    cut = cur + t[..., None] * (nxt - cur)                                        # (E, 8, 2)
    # Each input vertex emits [itself if inside] then [the crossing point if the edge crosses].
    emitted = np.stack([inside_cur, crosses], -1).reshape(e, 2 * _CAPACITY)       # (E, 16)
    points = np.stack([cur, cut], 2).reshape(e, 2 * _CAPACITY, 2)                 # (E, 16, 2)
    order = np.argsort(~emitted, axis=1, kind="stable")[:, :_CAPACITY]            # (E, 8)
    new_count = np.minimum(emitted.sum(1), _CAPACITY)
    return np.take_along_axis(points, order[..., None], 1), new_count


def intersection_area(boxes_p: np.ndarray, boxes_q: np.ndarray) -> np.ndarray:
    """(E, 5), (E, 5) boxes -> (E,) area of their intersection (0 where they only touch)."""
    p, q = box_corners(boxes_p), box_corners(boxes_q)                             # (E, 4, 2)
    poly = np.zeros((p.shape[0], _CAPACITY, 2))
    poly[:, :4] = p
    count = np.full(p.shape[0], 4)
    for i in range(4):  # the four edges of Q, counter-clockwise
        poly, count = _clip_half_plane(poly, count, q[:, i], q[:, (i + 1) % 4])
    x, y = poly[..., 0], poly[..., 1]
    idx = np.arange(_CAPACITY)
    nxt = np.where(idx[None] + 1 < count[:, None], idx[None] + 1, 0)
    used = idx[None] < count[:, None]
    cross = x * np.take_along_axis(y, nxt, 1) - np.take_along_axis(x, nxt, 1) * y  # (E, 8)
    twice_area = np.where(used, cross, 0.0).sum(1)
    return np.where(np.abs(twice_area) <= AREA_EPSILON, 0.0, np.abs(twice_area) / 2)


def boxes_overlap(boxes_p: np.ndarray, boxes_q: np.ndarray) -> np.ndarray:
    """(E, 5), (E, 5) boxes -> (E,) bool: the intersection has positive area."""
    boxes_p, boxes_q = np.asarray(boxes_p, np.float64), np.asarray(boxes_q, np.float64)
    reach = (np.hypot(boxes_p[:, 2], boxes_p[:, 3]) + np.hypot(boxes_q[:, 2], boxes_q[:, 3])) / 2
    gap = np.hypot(boxes_p[:, 0] - boxes_q[:, 0], boxes_p[:, 1] - boxes_q[:, 1])
    nonzero = (boxes_p[:, 2] * boxes_p[:, 3] != 0) & (boxes_q[:, 2] * boxes_q[:, 3] != 0)
    candidate = np.flatnonzero(nonzero & (gap <= reach * (1 + 1e-9)))
    result = np.zeros(boxes_p.shape[0], bool)
    if candidate.size:
        result[candidate] = intersection_area(boxes_p[candidate], boxes_q[candidate]) > 0
    return result
