"""A small hand-built sample scene: a signalised four-way intersection with WOMD-style map.

Until the simulated sample town exists, this module makes the scenes in ``data_samples/``:
a 2 + 2-lane crossroads with lane centres (incl. junction-internal turns), road lines, kerbs,
crosswalks, a speed bump, a driveway with a stop sign, traffic signals that change during the
scene, vehicles that drive straight, turn, queue at red and go, pedestrians, a cyclist, and a
toy LiDAR sweep. It is built from closed-form geometry, so every number is easy to check.

The toy sweep is NOT a ray cast: ground points on rings, labelled road or sidewalk, plus points
on the visible agent boxes, with no occlusion. It only exercises the LiDAR fields.

    python -m mgtr_ref.samples --out data_samples/handmade_intersection.tfrecord

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import argparse

import numpy as np

from mgtr_ref.scenario import (Crosswalk, Difficulty, Driveway, LaneCenter, LaneType, LidarClass,
                               LidarSweep, ObjectType, RequiredPrediction, RoadEdge, RoadEdgeType,
                               RoadLine, RoadLineType, Scenario, SignalState, SignalStates,
                               SpeedBump, StopSign, Tracks)

LANE_WIDTH = 3.5  # metres
HALF_ROAD = 2 * LANE_WIDTH  # two lanes per direction
ARM_LENGTH = 80.0  # metres from the centre to the end of each arm
STOP = 13.0  # distance of the stop line (end of approach lanes) from the centre
NUM_STEPS, CURRENT = 91, 10
SPACING = 0.5  # map point spacing, as in WOMD


def _rotation(k: int) -> np.ndarray:
    """(2, 2) rotation by k quarter turns."""
    c, s = np.round(np.cos(k * np.pi / 2)), np.round(np.sin(k * np.pi / 2))
    return np.array([[c, -s], [s, c]])


def _resample(points: np.ndarray, spacing: float = SPACING) -> np.ndarray:
    """(N, 2) polyline -> (M, 3) points every ``spacing`` metres along it, z = 0."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)  # (N-1,)
    arc = np.concatenate([[0.0], np.cumsum(seg)])  # (N,)
    s = np.linspace(0.0, arc[-1], max(int(round(arc[-1] / spacing)), 1) + 1)  # (M,)
    xy = np.stack([np.interp(s, arc, points[:, 0]), np.interp(s, arc, points[:, 1])], -1)
    return np.concatenate([xy, np.zeros((len(s), 1))], axis=1)  # (M, 3)


def _line(a, b) -> np.ndarray:
    return _resample(np.array([a, b], float))


def _bezier(p0, d0, p3, d3) -> np.ndarray:
    """A cubic curve from p0 (direction d0) to p3 (arriving with direction d3)."""
    p0, d0, p3, d3 = (np.asarray(v, float) for v in (p0, d0, p3, d3))
    reach = 0.45 * np.linalg.norm(p3 - p0)
    u = np.linspace(0, 1, 200)[:, None]  # (200, 1)
    ctrl = (p0, p0 + reach * d0, p3 - reach * d3, p3)
    curve = ((1 - u) ** 3 * ctrl[0] + 3 * (1 - u) ** 2 * u * ctrl[1]
             + 3 * (1 - u) * u ** 2 * ctrl[2] + u ** 3 * ctrl[3])  # (200, 2)
    return _resample(curve)


def _arm_lanes(k: int) -> dict[str, np.ndarray]:
    """Lane centres of arm k (k = 0 is the west arm, traffic arriving eastbound), rotated."""
    rot = _rotation(k)
    lanes = {}
    for i in range(2):  # 0 inner lane, 1 outer lane
        y = LANE_WIDTH / 2 + LANE_WIDTH * i
        lanes[f"in{i}"] = _line((-ARM_LENGTH, -y), (-STOP, -y))
        lanes[f"out{i}"] = _line((-STOP, y), (-ARM_LENGTH, y))
        lanes[f"straight{i}"] = _line((-STOP, -y), (STOP, -y))
    lanes["left"] = _bezier((-STOP, -LANE_WIDTH / 2), (1, 0), (LANE_WIDTH / 2, STOP), (0, 1))
    outer = LANE_WIDTH * 1.5
    lanes["right"] = _bezier((-STOP, -outer), (1, 0), (-outer, -STOP), (0, -1))
    for pts in lanes.values():
        pts[:, :2] = pts[:, :2] @ rot.T
    return lanes


def _map() -> tuple[list, dict[str, LaneCenter]]:
    """All map features, and the lane centres by name ('<arm>:<lane>')."""
    features, lanes, next_id = [], {}, [100]

    def new_id() -> int:
        next_id[0] += 1
        return next_id[0]

    for k in range(4):
        for name, pts in _arm_lanes(k).items():
            internal = not name.startswith(("in", "out"))  # junction lanes interpolate
            lane = LaneCenter(id=new_id(), polyline=pts, lane_type=LaneType.SURFACE_STREET,
                              speed_limit_mph=25.0, interpolating=internal)
            lanes[f"{k}:{name}"] = lane
    for k in range(4):  # connectivity: approach -> internal -> exit of the arm it reaches
        for i in range(2):
            pairs = [(f"{k}:in{i}", f"{k}:straight{i}"),
                     (f"{k}:straight{i}", f"{(k + 2) % 4}:out{i}")]
            if i == 0:
                pairs += [(f"{k}:in0", f"{k}:left"), (f"{k}:left", f"{(k + 3) % 4}:out0")]
            else:
                pairs += [(f"{k}:in1", f"{k}:right"), (f"{k}:right", f"{(k + 1) % 4}:out1")]
            for a, b in pairs:
                lanes[a].exit_lanes = np.append(lanes[a].exit_lanes, lanes[b].id)
                lanes[b].entry_lanes = np.append(lanes[b].entry_lanes, lanes[a].id)
    features += list(lanes.values())
    for k in range(4):
        rot = _rotation(k).T
        white = RoadLineType.BROKEN_SINGLE_WHITE
        segs = [((-ARM_LENGTH, 0), (-STOP, 0), RoadLineType.SOLID_DOUBLE_YELLOW),
                ((-ARM_LENGTH, -LANE_WIDTH), (-STOP, -LANE_WIDTH), white),
                ((-ARM_LENGTH, LANE_WIDTH), (-STOP, LANE_WIDTH), white)]
        for a, b, kind in segs:
            pts = _line(a, b)
            pts[:, :2] = pts[:, :2] @ rot
            features.append(RoadLine(id=new_id(), polyline=pts, line_type=kind))
        corner = np.array([-HALF_ROAD - 6.0, -HALF_ROAD - 6.0])  # kerb corner arc centre
        theta = np.linspace(np.pi / 2, 0, 30)
        arc = corner + 6.0 * np.stack([np.cos(theta), np.sin(theta)], -1)
        kerb = np.concatenate([[[-ARM_LENGTH, -HALF_ROAD]], arc, [[-HALF_ROAD, -ARM_LENGTH]]])
        edge = _resample(kerb)
        edge[:, :2] = edge[:, :2] @ rot
        features.append(RoadEdge(id=new_id(), polyline=edge, edge_type=RoadEdgeType.BOUNDARY))
        walk = np.array([[-12, -HALF_ROAD, 0], [-8.5, -HALF_ROAD, 0], [-8.5, HALF_ROAD, 0],
                         [-12, HALF_ROAD, 0]], float)
        walk[:, :2] = walk[:, :2] @ rot
        features.append(Crosswalk(id=new_id(), polygon=walk))
    features.append(SpeedBump(id=new_id(), polygon=np.array(
        [[40, -HALF_ROAD, 0], [41.5, -HALF_ROAD, 0], [41.5, 0, 0], [40, 0, 0]], float)))
    features.append(Driveway(id=new_id(), polygon=np.array(
        [[-45, HALF_ROAD, 0], [-40, HALF_ROAD, 0], [-40, HALF_ROAD + 6, 0],
         [-45, HALF_ROAD + 6, 0]], float)))
    features.append(StopSign(id=new_id(), position=np.array([-39.5, HALF_ROAD + 1.0, 0.0])))
    return features, lanes


def _signals(lanes: dict[str, LaneCenter]) -> SignalStates:
    """East-west green for 4.5 s, yellow 1 s, then red; north-south the opposite."""
    rows = []
    for t in range(NUM_STEPS):
        ew = SignalState.GO if t < 45 else SignalState.CAUTION if t < 55 else SignalState.STOP
        ns = SignalState.STOP if t < 55 else SignalState.GO
        for k in range(4):
            for i in range(2):
                lane = lanes[f"{k}:in{i}"]
                rows.append((t, lane.id, ew if k % 2 == 0 else ns, *lane.polyline[-1]))
    table = np.array(rows, float)  # (S, 6)
    return SignalStates(NUM_STEPS, table[:, 0].astype(np.int32), table[:, 1].astype(np.int64),
                        table[:, 2].astype(np.int32), table[:, 3:6].copy())

# name, type, route (lane names, or two end points for walkers), start offset (m), speed (m/s),
# waits at red until step (None: never waits), valid steps, box (length, width, height)
_VEHICLE, _WALKER, _BIKE = (4.6, 2.0, 1.6), (0.6, 0.6, 1.75), (1.8, 0.7, 1.7)


def _agent_plans(rng: np.random.Generator) -> list[dict]:
    jitter = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731
    return [
        dict(kind=ObjectType.VEHICLE, route=["0:in0", "0:straight0", "2:out0"],
             start=jitter(30, 36), speed=jitter(8, 10), box=_VEHICLE),  # the SDC
        dict(kind=ObjectType.VEHICLE, route=["0:in0", "0:left", "3:out0"],
             start=jitter(50, 55), speed=jitter(6, 7), box=_VEHICLE),  # turns left
        dict(kind=ObjectType.VEHICLE, route=["2:in1", "2:right", "3:out1"],
             start=jitter(40, 48), speed=jitter(6, 8), box=_VEHICLE),  # turns right
        dict(kind=ObjectType.VEHICLE, route=["1:in0", "1:straight0", "3:out0"],
             start=jitter(58, 60), speed=9.0, wait=55, box=_VEHICLE),  # queued at red, then goes
        dict(kind=ObjectType.VEHICLE, route=["1:in1", "1:straight1", "3:out1"],
             start=jitter(50, 53), speed=9.0, wait=55, box=(7.5, 2.5, 3.0)),  # truck behind
        dict(kind=ObjectType.VEHICLE, route=["2:in0", "2:straight0", "0:out0"],
             start=jitter(5, 15), speed=jitter(9, 11), box=_VEHICLE, valid_from=20),  # enters
        dict(kind=ObjectType.VEHICLE, route=[(-30.0, 5.9), (-30.001, 5.9)],
             start=0.0, speed=0.0, box=_VEHICLE, heading=np.pi),  # parked at the kerb
        dict(kind=ObjectType.PEDESTRIAN, route=[(-10.2, 10.0), (-10.2, -10.0)],
             start=jitter(0, 2), speed=jitter(1.2, 1.5), box=_WALKER),  # crossing west arm
        dict(kind=ObjectType.PEDESTRIAN, route=[(9.0, 25.0), (9.0, -25.0)],
             start=jitter(0, 3), speed=jitter(1.0, 1.4), box=_WALKER),  # on the sidewalk
        dict(kind=ObjectType.PEDESTRIAN, route=[(-25.0, -9.5), (-60.0, -9.5)],
             start=0.0, speed=jitter(1.1, 1.3), box=_WALKER, valid_until=70),  # walks away
        dict(kind=ObjectType.CYCLIST, route=["2:in1", "2:straight1", "0:out1"],
             start=jitter(35, 45), speed=jitter(4.5, 5.5), box=_BIKE),
    ]


def _route_points(route, lanes) -> np.ndarray:
    if isinstance(route[0], str):
        return np.concatenate([lanes[name].polyline[:, :2] for name in route])  # (N, 2)
    return _resample(np.array(route, float))[:, :2]


def _drive(plan: dict, lanes: dict[str, LaneCenter]) -> np.ndarray:
    """(T, 9) states along the route: arc length s(t), position, heading, velocity."""
    pts = _route_points(plan["route"], lanes)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-6])
    pts = pts[keep]  # drop repeated joints between lanes
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    t = np.arange(NUM_STEPS) * 0.1  # (T,)
    speed = np.full(NUM_STEPS, plan["speed"])  # (T,)
    if plan.get("wait") is not None:  # stands at the stop line, then accelerates at 2 m/s^2
        go = t - plan["wait"] * 0.1
        speed = np.clip(2.0 * go, 0.0, plan["speed"])
    s = plan["start"] + np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * 0.1)])
    s = np.clip(s, 0.0, arc[-1])
    xy = np.stack([np.interp(s, arc, pts[:, 0]), np.interp(s, arc, pts[:, 1])], -1)  # (T, 2)
    ahead = np.stack([np.interp(s + 0.5, arc, pts[:, 0]), np.interp(s + 0.5, arc, pts[:, 1])], -1)
    heading = np.arctan2(ahead[:, 1] - xy[:, 1], ahead[:, 0] - xy[:, 0])  # (T,)
    if "heading" in plan:
        heading[:] = plan["heading"]
    velocity = np.gradient(xy, 0.1, axis=0)  # (T, 2)
    length, width, height = plan["box"]
    box = np.tile([height / 2, length, width, height], (NUM_STEPS, 1))  # (T, 4) z and size
    return np.column_stack([xy, box, heading, velocity])  # (T, 9)


def _toy_lidar(tracks: Tracks, sdc: int, rng: np.random.Generator) -> LidarSweep:
    """Ground rings and agent-box points around the SDC (no occlusion; see module docstring)."""
    origin = tracks.states[sdc, CURRENT, :2]
    ranges = 3.0 * 1.12 ** np.arange(22)  # (R,) ring radii, denser near the car
    azimuth = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    r, a = np.meshgrid(ranges, azimuth, indexing="ij")
    ground = np.stack([origin[0] + r * np.cos(a), origin[1] + r * np.sin(a)], -1).reshape(-1, 2)
    on_road = (np.abs(ground) < HALF_ROAD).any(axis=1)
    labels = [np.where(on_road, LidarClass.ROAD, LidarClass.SIDEWALK)]
    points = [np.column_stack([ground, np.where(on_road, 0.0, 0.15)])]
    classes = {ObjectType.VEHICLE: LidarClass.CAR, ObjectType.PEDESTRIAN: LidarClass.PEDESTRIAN,
               ObjectType.CYCLIST: LidarClass.BICYCLIST}
    for i in range(len(tracks)):
        x, y, z, length, width, height, heading = tracks.states[i, CURRENT, :7]
        if i == sdc or not tracks.valid[i, CURRENT] or np.hypot(x - origin[0], y - origin[1]) > 60:
            continue
        local = rng.uniform(-0.5, 0.5, (150, 3)) * [length, width, height]  # (150, 3) in the box
        local[:, 1] = np.sign(local[:, 1]) * width / 2  # on the long sides
        c, s = np.cos(heading), np.sin(heading)
        points.append(np.column_stack([x + c * local[:, 0] - s * local[:, 1],
                                       y + s * local[:, 0] + c * local[:, 1], z + local[:, 2]]))
        labels.append(np.full(150, classes[ObjectType(tracks.object_types[i])]))
    world = np.concatenate(points)  # (N, 3)
    pose = np.eye(4)
    pose[:3, 3] = [origin[0], origin[1], 1.9]  # roof sensor, axes aligned with the world
    local = world - pose[:3, 3]
    intensity = rng.uniform(0.05, 0.6, (len(world), 1))
    return LidarSweep(points=np.hstack([local, intensity]).astype(np.float32),
                      labels=np.concatenate(labels).astype(np.uint8), sensor_to_world=pose,
                      time_index=CURRENT)


def make_intersection_scene(seed: int = 0) -> Scenario:
    """One hand-built intersection scene; ``seed`` varies start positions and speeds."""
    rng = np.random.default_rng(seed)
    features, lanes = _map()
    plans = _agent_plans(rng)
    states = np.stack([_drive(p, lanes) for p in plans])  # (A, T, 9)
    valid = np.ones(states.shape[:2], bool)  # (A, T)
    for i, plan in enumerate(plans):
        valid[i, :plan.get("valid_from", 0)] = False
        valid[i, plan.get("valid_until", NUM_STEPS):] = False
    states[~valid] = 0.0  # WOMD stores zeros at invalid steps
    tracks = Tracks(ids=np.arange(1, len(plans) + 1, dtype=np.int32),
                    object_types=np.array([p["kind"] for p in plans], np.int32),
                    states=states, valid=valid)
    to_predict = [RequiredPrediction(i, level) for i, level in
                  ((1, Difficulty.LEVEL_1), (3, Difficulty.LEVEL_2), (7, Difficulty.LEVEL_1),
                   (10, Difficulty.LEVEL_2))]
    return Scenario(scenario_id=f"handmade_{seed:04d}",
                    timestamps_seconds=np.round(np.arange(NUM_STEPS) * 0.1, 6),
                    current_time_index=CURRENT, tracks=tracks, sdc_track_index=0,
                    tracks_to_predict=to_predict,
                    objects_of_interest=tracks.ids[[1, 3]].copy(), map_features=features,
                    signals=_signals(lanes), lidar=_toy_lidar(tracks, 0, rng))


def main(argv: list[str] | None = None) -> None:
    from mgtr_ref.io import write_scenarios

    parser = argparse.ArgumentParser(description="Write the hand-built sample scenes.")
    parser.add_argument("--out", required=True, help="TFRecord file to write")
    parser.add_argument("--scenes", type=int, default=3, help="number of scenes (seeds 0..N-1)")
    args = parser.parse_args(argv)
    count = write_scenarios(args.out, (make_intersection_scene(s) for s in range(args.scenes)))
    print(f"wrote {count} scenes to {args.out}")


if __name__ == "__main__":
    main()
