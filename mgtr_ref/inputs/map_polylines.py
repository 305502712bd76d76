"""Multi-granular map polylines {P_M^(i)} (paper Sec. III-A.1, Eq. 1).

Every map feature (lane centres, road lines, road edges, crosswalk / speed-bump / driveway
outlines, stop signs) is resampled evenly every ``map_point_spacing`` = 0.5 m along its length
(polygons are closed first), then cut into consecutive pieces of ``N_s^(i)`` points for each
granularity ``i``: by default 10 points (5 m) and 20 points (10 m), as the paper states (Sec.
IV-B). "With a high sample rate, the same road centerline will be sampled into more polylines":
one 40 m lane gives 8 fine and 4 coarse polylines. The last piece of a feature may be shorter
and is padded (``point_mask``).

Per point, ``C_m`` = 31 features, computed here in the world frame and rotated into each target
agent's frame by ``in_frame``:

    ====  =============================================================
    0-2   x, y, z
    3-4   unit direction of travel (dx, dy)
    5     signed curvature (1/m): heading change per metre
    6     speed limit (m/s; 0 where the feature has none)
    7-26  map type one-hot (``MAP_TYPES``, 20)
    27-30 signal of the lane at the current step: none, stop, caution, go
    ====  =============================================================

The token position of a polyline is the mean of its valid points.

Taught in notebook 04 (``notebooks/04_multi_granular_map.ipynb``).

Deviations from the paper: the point features go beyond "positions, curvature, speed limit"
with the type and the current traffic-signal state (MTR has the type but no signals).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mgtr_ref.inputs.config import InputConfig
from mgtr_ref.inputs.frames import AgentFrame
from mgtr_ref.scenario import (Crosswalk, Driveway, LaneCenter, RoadEdge, RoadLine, Scenario,
                               SignalState, SpeedBump, StopSign, feature_points)

MAP_TYPES = (["lane_undefined", "lane_freeway", "lane_surface_street", "lane_bike"]
             + [f"road_line_{i}" for i in range(9)]
             + ["road_edge_unknown", "road_edge_boundary", "road_edge_median",
                "stop_sign", "crosswalk", "speed_bump", "driveway"])
# The point feature columns of the module docstring's table, by name.
POINT_XYZ, POINT_DIRECTION, POINT_CURVATURE, POINT_SPEED = slice(0, 3), slice(3, 5), 5, 6
TYPE_START = 7                             # then one column per MAP_TYPES entry
SIGNAL_START = TYPE_START + len(MAP_TYPES)  # then none, stop, caution, go
NUM_MAP_FEATURES = SIGNAL_START + 4        # C_m = 31
MPH_TO_MPS = 0.44704
_SIGNAL_GROUP = {SignalState.ARROW_STOP: 1, SignalState.STOP: 1, SignalState.FLASHING_STOP: 1,
                 SignalState.ARROW_CAUTION: 2, SignalState.CAUTION: 2,
                 SignalState.FLASHING_CAUTION: 2, SignalState.ARROW_GO: 3, SignalState.GO: 3}


@dataclass(frozen=True)
class MapPolylines:
    """All map polylines of a scene at every granularity, in the world frame."""

    points: np.ndarray       # (P, N_s max, C_m) float32 point features (world frame)
    point_mask: np.ndarray   # (P, N_s max) bool
    granularity: np.ndarray  # (P,) int64 index i into InputConfig.map_polyline_points
    positions: np.ndarray    # (P, 3) float64 mean of valid points (token position)

    def in_frame(self, frame: AgentFrame, keep: np.ndarray) -> np.ndarray:
        """(P', N_s, C_m) features of polylines ``keep`` in a target agent's frame."""
        pts = self.points[keep].copy()
        pts[..., POINT_XYZ] = frame.points(pts[..., POINT_XYZ])
        pts[..., POINT_DIRECTION] = frame.vectors(pts[..., POINT_DIRECTION])
        pts[~self.point_mask[keep]] = 0.0
        return pts


def _type_index(feature) -> int:
    if isinstance(feature, LaneCenter):
        return int(feature.lane_type) if 0 <= feature.lane_type <= 3 else 0
    if isinstance(feature, RoadLine):
        return 4 + (int(feature.line_type) if 0 <= feature.line_type <= 8 else 0)
    if isinstance(feature, RoadEdge):
        return 13 + (int(feature.edge_type) if 0 <= feature.edge_type <= 2 else 0)
    order = (StopSign, Crosswalk, SpeedBump, Driveway)
    return 16 + next(i for i, kind in enumerate(order) if isinstance(feature, kind))


def resample(points: np.ndarray, spacing: float, closed: bool) -> np.ndarray:
    """(N, 3) polyline -> (M, 3) points every ``spacing`` metres along it (ends kept); no
    points for none."""
    if len(points) == 0:
        return points.reshape(0, 3)
    if closed and len(points) > 2:
        points = np.concatenate([points, points[:1]])
    seg = np.linalg.norm(np.diff(points[:, :2], axis=0), axis=1)                 # (N-1,)
    keep = np.r_[True, seg > 1e-6]                                               # drop repeats
    points, arc = points[keep], np.r_[0.0, np.cumsum(seg[keep[1:]])]
    if len(points) < 2:
        return points[:1]
    num = max(int(np.ceil(arc[-1] / spacing - 1e-6)), 1) + 1  # robust to rounding of arc
    s = np.linspace(0.0, arc[-1], num)
    return np.stack([np.interp(s, arc, points[:, d]) for d in range(3)], -1)


def point_features(points: np.ndarray, type_index: int, speed: float, signal: int) -> np.ndarray:
    """(M, 3) evenly spaced points -> (M, C_m) world-frame features (module docstring)."""
    m = len(points)
    d = np.diff(points[:, :2], axis=0)                                           # (M-1, 2)
    d = np.concatenate([d, d[-1:]]) if m > 1 else np.zeros((1, 2))
    length = np.linalg.norm(d, axis=1, keepdims=True)
    direction = np.where(length > 0, d / np.maximum(length, 1e-9), 0.0)          # (M, 2)
    heading = np.unwrap(np.arctan2(direction[:, 1], direction[:, 0]))
    curvature = np.gradient(heading) / np.maximum(length[:, 0], 1e-3) if m > 2 else np.zeros(m)
    out = np.zeros((m, NUM_MAP_FEATURES), np.float32)
    out[:, POINT_XYZ], out[:, POINT_DIRECTION] = points, direction
    out[:, POINT_CURVATURE], out[:, POINT_SPEED] = curvature, speed
    out[:, TYPE_START + type_index] = 1.0
    out[:, SIGNAL_START + signal] = 1.0
    return out


def _lane_signals(scenario: Scenario) -> dict[int, int]:
    """Lane id -> signal group (1 stop, 2 caution, 3 go) at the current step."""
    sig = scenario.signals
    idx = sig.at(scenario.current_time_index)
    return {int(sig.lane_id[i]): _SIGNAL_GROUP.get(int(sig.state[i]), 0) for i in idx}


def map_polylines(scenario: Scenario, config: InputConfig) -> MapPolylines:
    """Every feature of the scene, resampled and cut at every granularity (world frame)."""
    signals = _lane_signals(scenario)
    n_max = max(config.map_polyline_points)
    pieces, masks, grans = [], [], []
    for feature in scenario.map_features:  # a few hundred features per scene
        closed = isinstance(feature, (Crosswalk, SpeedBump, Driveway))
        pts = resample(feature_points(feature), config.map_point_spacing, closed)
        if not len(pts):        # a feature without points (WOMD allows it) draws nothing
            continue
        speed = getattr(feature, "speed_limit_mph", 0.0) * MPH_TO_MPS
        feats = point_features(pts, _type_index(feature), speed, signals.get(feature.id, 0))
        for g, n in enumerate(config.map_polyline_points):
            for start in range(0, len(feats), n):
                chunk = feats[start: start + n]
                padded = np.zeros((n_max, NUM_MAP_FEATURES), np.float32)
                padded[: len(chunk)] = chunk
                pieces.append(padded)
                masks.append(np.arange(n_max) < len(chunk))
                grans.append(g)
    points = np.stack(pieces) if pieces else np.zeros((0, n_max, NUM_MAP_FEATURES), np.float32)
    mask = np.stack(masks) if masks else np.zeros((0, n_max), bool)
    count = np.maximum(mask.sum(1, keepdims=True), 1)
    positions = (points[..., POINT_XYZ].astype(np.float64) * mask[..., None]).sum(1) / count
    return MapPolylines(points=points, point_mask=mask, granularity=np.array(grans, np.int64),
                        positions=positions)
