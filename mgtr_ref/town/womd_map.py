"""A SUMO network as a WOMD map: lane centres, road lines, road edges, crosswalks, stop signs.

WOMD's map is vector features (``book/reference.md`` section 3); we make
them from the SUMO network the way an HD map describes a road:

* **Lane centres** for every lane a vehicle or bicycle may use (bike-only lanes are
  ``BIKE_LANE``, lanes of 90 km/h and more ``FREEWAY``), plus one *junction lane* per
  connection through a junction (SUMO's internal lanes, chained), with entry and exit lanes,
  left and right neighbours within a road, and their boundaries.
* **Road lines** between lanes of one direction (broken white; solid white next to a bike lane)
  and between the two directions of a road (solid double yellow).
* **Road edges**: the kerb on the right of the rightmost lane, and on the left of one-way roads.
* **Crosswalks** (SUMO's pedestrian crossings as polygons), **stop signs** on every approach of
  an all-way-stop junction, and occasionally a **speed bump** across a road.

Sidewalks, walking areas, footpaths, buildings and vegetation are *not* map features (WOMD has
none of them): LiDAR sees them, the map does not. Every point list is resampled every 0.5 m.
``SignalTable`` tells which junction lane each traffic-light link controls, to write
``dynamic_map_states`` from the simulation.

Taught in notebook 02 (``notebooks/02_sample_town.ipynb``).

Deviations from the paper: none (see ``book/deviations.md`` for the simulated data).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mgtr_ref.inputs.map_polylines import resample
from mgtr_ref.scenario import (BoundarySegment, Crosswalk, LaneCenter, LaneNeighbor, LaneType,
                               RoadEdge, RoadEdgeType, RoadLine, RoadLineType, SpeedBump,
                               StopSign)

SPACING = 0.5              # m between map points, as in WOMD
MPS_TO_MPH = 1 / 0.44704
FREEWAY_SPEED = 25.0       # m/s (90 km/h) and faster: a freeway lane


@dataclass
class SignalTable:
    """Traffic-light link -> (junction lane feature id, stop point (3,))."""

    links: dict[str, dict[int, tuple[int, np.ndarray]]] = field(default_factory=dict)


def _xyz(shape) -> np.ndarray:
    pts = np.asarray(shape, np.float64)
    return np.c_[pts[:, :2], np.zeros(len(pts))] if pts.shape[1] == 2 else pts


def _dense(shape) -> np.ndarray:
    return resample(_xyz(shape), SPACING, closed=False)


def offset_polyline(points: np.ndarray, distance: float) -> np.ndarray:
    """(N, 3) polyline shifted ``distance`` metres to its left (negative: right)."""
    d = np.gradient(points[:, :2], axis=0)
    normal = np.stack([-d[:, 1], d[:, 0]], 1) / np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]
    out = points.copy()
    out[:, :2] += distance * normal
    return out


def drivable(lane) -> bool:
    return lane.allows("passenger") or lane.allows("bicycle") or lane.allows("bus")


def _lane_type(lane) -> int:
    if lane.allows("bicycle") and not lane.allows("passenger"):
        return LaneType.BIKE_LANE
    return LaneType.FREEWAY if lane.getSpeed() >= FREEWAY_SPEED else LaneType.SURFACE_STREET


class _Builder:
    """Collects features with running ids (one scene's map)."""

    def __init__(self):
        self.features: list = []
        self.lane_ids: dict[str, int] = {}

    def next_id(self) -> int:
        return len(self.features) + 1

    def add(self, feature) -> int:
        self.features.append(feature)
        return feature.id

    def lane(self, sumo_id: str, points, lane, interpolating: bool) -> LaneCenter:
        feature = LaneCenter(id=self.next_id(), polyline=points, lane_type=_lane_type(lane),
                             speed_limit_mph=lane.getSpeed() * MPS_TO_MPH,
                             interpolating=interpolating)
        self.lane_ids[sumo_id] = self.add(feature)
        return feature


def _via_chain(net, connection):
    """Shapes of the internal lanes a connection runs through (may be several)."""
    shapes, via = [], connection.getViaLaneID()
    while via:
        lane = net.getLane(via)
        shapes.append(_xyz(lane.getShape()))
        nxt = lane.getOutgoing()
        via = nxt[0].getViaLaneID() if nxt else ""
    return np.concatenate(shapes) if shapes else None


def _road_lanes(b: _Builder, edges) -> dict[str, LaneCenter]:
    lanes = {}
    for edge in edges:  # normal roads
        for lane in edge.getLanes():
            if drivable(lane):
                lanes[lane.getID()] = b.lane(lane.getID(), _dense(lane.getShape()), lane, False)
    return lanes


def _junction_lanes(b: _Builder, net, lanes: dict, signals: SignalTable) -> None:
    for sumo_id, feature in list(lanes.items()):
        for conn in net.getLane(sumo_id).getOutgoing():
            to = conn.getToLane().getID()
            if to not in lanes:
                continue
            chain = _via_chain(net, conn)
            if chain is None:
                feature.exit_lanes = np.append(feature.exit_lanes, lanes[to].id)
                lanes[to].entry_lanes = np.append(lanes[to].entry_lanes, feature.id)
                continue
            junction = b.lane(conn.getViaLaneID(), resample(chain, SPACING, closed=False),
                              net.getLane(sumo_id), True)
            junction.entry_lanes = np.array([feature.id], np.int64)
            junction.exit_lanes = np.array([lanes[to].id], np.int64)
            feature.exit_lanes = np.append(feature.exit_lanes, junction.id)
            lanes[to].entry_lanes = np.append(lanes[to].entry_lanes, junction.id)
            if conn.getTLSID():
                signals.links.setdefault(conn.getTLSID(), {})[conn.getTLLinkIndex()] = (
                    junction.id, feature.polyline[-1].copy())


def _boundary(b: _Builder, points, kind, value) -> int:
    feature_id = b.next_id()
    if kind is RoadEdge:
        return b.add(RoadEdge(id=feature_id, polyline=points, edge_type=value))
    return b.add(RoadLine(id=feature_id, polyline=points, line_type=value))


def _segment(lane: LaneCenter, feature_id: int, kind: int) -> BoundarySegment:
    return BoundarySegment(lane_start_index=0, lane_end_index=len(lane.polyline) - 1,
                           boundary_feature_id=feature_id, boundary_type=kind)


def _edge_lines(b: _Builder, edge, lanes: dict, reverse_done: set) -> None:
    """Neighbours, road lines and road edges of one road's lanes (module docstring)."""
    own = [(lane, lanes[lane.getID()]) for lane in edge.getLanes() if lane.getID() in lanes]
    for (lane, feature), (_, left) in zip(own[:-1], own[1:], strict=True):
        bike = LaneType.BIKE_LANE in (feature.lane_type, left.lane_type)
        kind = RoadLineType.SOLID_SINGLE_WHITE if bike else RoadLineType.BROKEN_SINGLE_WHITE
        line = _boundary(b, offset_polyline(feature.polyline, lane.getWidth() / 2), RoadLine, kind)
        feature.left_boundaries.append(_segment(feature, line, kind))
        left.right_boundaries.append(_segment(left, line, kind))
        feature.left_neighbors.append(LaneNeighbor(left.id, 0, len(feature.polyline) - 1, 0,
                                                   len(left.polyline) - 1))
        left.right_neighbors.append(LaneNeighbor(feature.id, 0, len(left.polyline) - 1, 0,
                                                 len(feature.polyline) - 1))
    if not own:
        return
    (first, rightmost), (last, leftmost) = own[0], own[-1]
    kerb = _boundary(b, offset_polyline(rightmost.polyline, -first.getWidth() / 2), RoadEdge,
                     RoadEdgeType.BOUNDARY)
    rightmost.right_boundaries.append(_segment(rightmost, kerb, RoadLineType.UNKNOWN))
    reverse = [e for e in edge.getToNode().getOutgoing() if e.getToNode() == edge.getFromNode()]
    left_points = offset_polyline(leftmost.polyline, last.getWidth() / 2)
    if not reverse:  # one-way road: a kerb on the left too
        _boundary(b, left_points, RoadEdge, RoadEdgeType.BOUNDARY)
    elif reverse[0].getID() not in reverse_done:
        kind = RoadLineType.SOLID_DOUBLE_YELLOW
        line = _boundary(b, left_points, RoadLine, kind)
        leftmost.left_boundaries.append(_segment(leftmost, line, kind))
        reverse_done.add(edge.getID())


def _crosswalks(b: _Builder, net) -> None:
    for edge in net.getEdges(withInternal=True):
        if edge.getFunction() != "crossing":
            continue
        lane = edge.getLanes()[0]
        centre = _xyz(lane.getShape())[[0, -1]]                          # (2, 3)
        side = offset_polyline(centre, lane.getWidth() / 2)
        other = offset_polyline(centre, -lane.getWidth() / 2)
        polygon = np.concatenate([side, other[::-1]])                    # 4 corners
        b.add(Crosswalk(id=b.next_id(), polygon=resample(polygon, SPACING, closed=True)))


def _stop_signs(b: _Builder, net, lanes: dict) -> None:
    for node in net.getNodes():
        if node.getType() != "allway_stop":
            continue
        for edge in node.getIncoming():  # one sign per approach
            ids = [lanes[lane.getID()].id for lane in edge.getLanes() if lane.getID() in lanes]
            if ids:
                position = lanes[edge.getLanes()[-1].getID()].polyline[-1].copy()
                b.add(StopSign(id=b.next_id(), position=position, lanes=np.array(ids, np.int64)))


def _speed_bumps(b: _Builder, edges, lanes: dict, rng, rate: float) -> None:
    for edge in edges:
        own = [lanes[lane.getID()] for lane in edge.getLanes() if lane.getID() in lanes]
        if not own or rng.random() >= rate or len(own[0].polyline) < 20:
            continue
        mid = len(own[0].polyline) // 2
        span = slice(mid - 1, mid + 2, 2)                                  # 1 m along the road
        right = offset_polyline(own[0].polyline, -edge.getLanes()[0].getWidth() / 2)[span]
        left = offset_polyline(own[-1].polyline, edge.getLanes()[-1].getWidth() / 2)[span]
        polygon = np.concatenate([right, left[::-1]])                    # 4 corners, 1 m deep
        b.add(SpeedBump(id=b.next_id(), polygon=resample(polygon, SPACING, closed=True)))


def network_map(net, rng: np.random.Generator, speed_bump_rate: float = 0.05):
    """All map features of a SUMO network, and the traffic-light link table."""
    b, signals = _Builder(), SignalTable()
    edges = [e for e in net.getEdges() if e.getFunction() == ""]
    lanes = _road_lanes(b, edges)
    _junction_lanes(b, net, lanes, signals)
    done: set = set()
    for edge in edges:  # lines and kerbs, road by road
        _edge_lines(b, edge, lanes, done)
    _crosswalks(b, net)
    _stop_signs(b, net, lanes)
    _speed_bumps(b, edges, lanes, rng, speed_bump_rate)
    return b.features, signals, b.lane_ids
