"""WOMD ``Scenario`` protos <-> ``mgtr_ref.scenario.Scenario``.

``decode_scenario`` turns the bytes of one record into the typed container and checks what the
rest of the project relies on (consistent step counts, indices in range, at least one valid
agent); ``encode_scenario`` is its exact inverse: doubles survive bit for bit, and the values
WOMD stores as ``float`` are already float32 values in the container.

Taught in notebook 01 (``notebooks/01_scenes.ipynb``).

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

from itertools import chain

import numpy as np
from google.protobuf.message import DecodeError

from mgtr_ref.io import wire, womd_lidar
from mgtr_ref.io.errors import FieldError
from mgtr_ref.io.womd_schema import MapPointProto, ObjectStateProto, ScenarioProto
from mgtr_ref.scenario import (MAP_FEATURE_KINDS, STATE_FIELDS, BoundarySegment, Crosswalk,
                               Driveway, LaneCenter, LaneNeighbor, LidarSweep, RequiredPrediction,
                               RoadEdge, RoadLine, Scenario, SignalStates, SpeedBump, StopSign,
                               Tracks)

# Column names of wire.OBJECT_STATE_LAYOUT, in the order of scenario.STATE_FIELDS.
_STATE_COLUMNS = ("center_x", "center_y", "center_z", "length", "width", "height", "heading",
                  "velocity_x", "velocity_y")
assert len(_STATE_COLUMNS) == len(STATE_FIELDS)
# Map-feature kinds whose points are a "polyline" and those whose points are a "polygon".
_POLYLINE_KINDS = {"lane": LaneCenter, "road_line": RoadLine, "road_edge": RoadEdge}
_POLYGON_KINDS = {"crosswalk": Crosswalk, "speed_bump": SpeedBump, "driveway": Driveway}


def decode_scenario(data: bytes) -> Scenario:
    """Parse and check the bytes of one WOMD ``Scenario`` record (spec section 8)."""
    msg = ScenarioProto()
    try:
        msg.ParseFromString(data)
    except DecodeError as error:
        raise FieldError("<message>", f"not a WOMD Scenario proto ({error})") from None
    if not msg.scenario_id:
        raise FieldError("scenario_id", "missing: this record is not a WOMD Scenario")
    tracks = _decode_tracks(msg)
    scenario = Scenario(
        scenario_id=msg.scenario_id,
        timestamps_seconds=np.array(msg.timestamps_seconds, np.float64),  # (L,)
        current_time_index=msg.current_time_index,
        tracks=tracks,
        sdc_track_index=msg.sdc_track_index,
        tracks_to_predict=[RequiredPrediction(r.track_index, r.difficulty)
                           for r in msg.tracks_to_predict],
        objects_of_interest=np.array(msg.objects_of_interest, np.int32),  # (I,)
        map_features=_decode_map(msg),
        signals=_decode_signals(msg),
        **_decode_lidar(msg))
    check_scenario(scenario)
    return scenario


def check_scenario(scenario: Scenario) -> None:
    """Raise ``FieldError`` unless the scene is usable: steps agree, indices are in range."""
    num_agents, num_steps = scenario.tracks.valid.shape
    if num_agents == 0:
        hint = (" (a WOMD-LiDAR record: merge it into its motion file with mgtr-ref "
                "merge-lidar)" if scenario.has_lidar else "")
        raise FieldError("tracks", "the scenario has no tracks" + hint)
    if len(scenario.timestamps_seconds) not in (0, num_steps):
        raise FieldError("timestamps_seconds", f"{len(scenario.timestamps_seconds)} "
                         f"timestamps for {num_steps} states per track")
    if not 0 <= scenario.current_time_index < num_steps:
        raise FieldError("current_time_index", f"{scenario.current_time_index} is outside "
                         f"0..{num_steps - 1}")
    if not scenario.tracks.valid[:, scenario.current_time_index].any():
        raise FieldError("tracks.states.valid", "no agent is valid at the current step "
                         f"{scenario.current_time_index}: nothing to predict from")
    if not 0 <= scenario.sdc_track_index < num_agents:
        raise FieldError("sdc_track_index", f"{scenario.sdc_track_index} is outside "
                         f"0..{num_agents - 1}")
    for i, required in enumerate(scenario.tracks_to_predict):
        if not 0 <= required.track_index < num_agents:
            raise FieldError(f"tracks_to_predict[{i}].track_index", f"{required.track_index} "
                             f"is outside 0..{num_agents - 1}")


def _decode_tracks(msg) -> Tracks:
    num_agents = len(msg.tracks)
    num_steps = len(msg.timestamps_seconds) or (len(msg.tracks[0].states) if num_agents else 0)
    for i, track in enumerate(msg.tracks):
        if len(track.states) != num_steps:
            raise FieldError(f"tracks[{i}].states", f"{len(track.states)} states, expected "
                             f"{num_steps} (one per timestamp)")
    blobs = list(chain.from_iterable(track.states for track in msg.tracks))  # A*T messages
    try:
        cols = wire.decode_flat_or_parse(blobs, wire.OBJECT_STATE_LAYOUT, ObjectStateProto)
    except wire.NotFlat as error:
        raise FieldError("tracks.states", str(error)) from None
    states = np.stack([cols[c].astype(np.float64) for c in _STATE_COLUMNS], axis=-1)  # (A*T, 9)
    return Tracks(ids=np.array([t.id for t in msg.tracks], np.int32),
                  object_types=np.array([t.object_type for t in msg.tracks], np.int32),
                  states=states.reshape(num_agents, num_steps, len(STATE_FIELDS)),
                  valid=cols["valid"].astype(bool).reshape(num_agents, num_steps))


def _decode_points(blobs: list) -> np.ndarray:
    """(N, 3) float64 points from serialized ``MapPoint`` messages."""
    try:
        cols = wire.decode_flat_or_parse(blobs, wire.MAP_POINT_LAYOUT, MapPointProto)
    except wire.NotFlat as error:
        raise FieldError("map_features.polyline", str(error)) from None
    return np.stack([cols["x"], cols["y"], cols["z"]], axis=-1)  # (N, 3)


def _decode_map(msg) -> list:
    """Every map feature, in file order. All points are decoded in one vectorised pass."""
    kinds, parts, blobs = [], [], []
    for i, feature in enumerate(msg.map_features):
        kind = feature.WhichOneof("data")
        if kind is None:
            raise FieldError(f"map_features[{i}]", "no feature data (unknown feature kind?)")
        part = getattr(feature, kind)
        points = part.polyline if kind in _POLYLINE_KINDS else getattr(part, "polygon", ())
        kinds.append(kind)
        parts.append(part)
        blobs.append(points)
    counts = np.array([len(b) for b in blobs], np.int64)  # (F,)
    all_points = _decode_points(list(chain.from_iterable(blobs)))  # (sum N, 3)
    point_sets = np.split(all_points, np.cumsum(counts)[:-1]) if len(counts) else []
    return [_make_feature(f.id, k, p, pts)
            for f, k, p, pts in zip(msg.map_features, kinds, parts, point_sets, strict=True)]


def _make_feature(feature_id: int, kind: str, part, points: np.ndarray):
    if kind == "lane":
        return LaneCenter(
            id=feature_id, polyline=points, lane_type=part.type,
            speed_limit_mph=part.speed_limit_mph, interpolating=part.interpolating,
            entry_lanes=np.array(part.entry_lanes, np.int64),
            exit_lanes=np.array(part.exit_lanes, np.int64),
            left_neighbors=[_neighbor(n) for n in part.left_neighbors],
            right_neighbors=[_neighbor(n) for n in part.right_neighbors],
            left_boundaries=[_boundary(b) for b in part.left_boundaries],
            right_boundaries=[_boundary(b) for b in part.right_boundaries])
    if kind == "road_line":
        return RoadLine(id=feature_id, polyline=points, line_type=part.type)
    if kind == "road_edge":
        return RoadEdge(id=feature_id, polyline=points, edge_type=part.type)
    if kind == "stop_sign":
        p = part.position
        return StopSign(id=feature_id, position=np.array([p.x, p.y, p.z], np.float64),
                        lanes=np.array(part.lane, np.int64))
    return _POLYGON_KINDS[kind](id=feature_id, polygon=points)


def _boundary(b) -> BoundarySegment:
    return BoundarySegment(b.lane_start_index, b.lane_end_index, b.boundary_feature_id,
                           b.boundary_type)


def _neighbor(n) -> LaneNeighbor:
    return LaneNeighbor(n.feature_id, n.self_start_index, n.self_end_index,
                        n.neighbor_start_index, n.neighbor_end_index,
                        [_boundary(b) for b in n.boundaries])


def _decode_signals(msg) -> SignalStates:
    rows = [(t, s.lane, s.state, s.stop_point.x, s.stop_point.y, s.stop_point.z)
            for t, dms in enumerate(msg.dynamic_map_states) for s in dms.lane_states]
    table = np.array(rows, np.float64).reshape(len(rows), 6)  # (S, 6)
    return SignalStates(num_steps=len(msg.dynamic_map_states),
                        step=table[:, 0].astype(np.int32),
                        lane_id=np.array([r[1] for r in rows], np.int64),  # exact int64
                        state=table[:, 2].astype(np.int32),
                        stop_point=np.ascontiguousarray(table[:, 3:6]))


def _decode_lidar(msg) -> dict:
    """``lidar`` and ``compressed_frame_laser_data`` of the ``Scenario``.

    Three layouts: our sweep in field 12 with its labels in ``mgtr_lidar_sweep`` (written since
    WOMD-LiDAR support; field 12 is rebuilt from the sweep on writing, so it is not kept,
    unless earlier frames hold sweeps too);
    our older layout, the points themselves in ``mgtr_lidar_sweep``; and real WOMD-LiDAR,
    field 12 alone, kept byte for byte, whose sweep is read from the current step's frame."""
    frames = list(msg.compressed_frame_laser_data)
    if not msg.HasField("mgtr_lidar_sweep"):
        if not frames:
            return {"lidar": None}
        return {"lidar": womd_lidar.sweep_of_real_frame(frames, msg.current_time_index),
                "compressed_frame_laser_data": frames}
    sweep = msg.mgtr_lidar_sweep
    labels = np.frombuffer(sweep.labels, np.uint8)
    if labels.size != sweep.num_points:
        raise FieldError("mgtr_lidar_sweep.labels", f"{labels.size} labels stored, "
                                                    f"{sweep.num_points} announced")
    if sweep.HasField("range_image_laser"):
        lidar = womd_lidar.sweep_from_frames(frames, labels.copy(), sweep.time_index,
                                             sweep.range_image_laser)
        if womd_lidar.frames_hold_only(frames, sweep.time_index):
            return {"lidar": lidar}          # field 12 is rebuilt from the sweep on writing
        return {"lidar": lidar, "compressed_frame_laser_data": frames}   # earlier sweeps too
    points = np.frombuffer(sweep.points_xyzi, "<f4")
    if points.size != 4 * sweep.num_points:
        raise FieldError("mgtr_lidar_sweep", f"{points.size // 4} points stored, "
                                             f"{sweep.num_points} announced")
    if len(sweep.sensor_to_world) != 16:
        raise FieldError("mgtr_lidar_sweep.sensor_to_world",
                         f"{len(sweep.sensor_to_world)} values, expected 16 (a 4x4 matrix)")
    lidar = LidarSweep(points=points.astype(np.float32).reshape(-1, 4), labels=labels.copy(),
                       sensor_to_world=np.array(sweep.sensor_to_world, np.float64).reshape(4, 4),
                       time_index=sweep.time_index)
    return {"lidar": lidar, "compressed_frame_laser_data": frames}


def encode_scenario(scenario: Scenario) -> bytes:
    """Serialize a scenario as one WOMD ``Scenario`` record (inverse of ``decode_scenario``)."""
    check_scenario(scenario)
    msg = ScenarioProto(scenario_id=scenario.scenario_id,
                        current_time_index=scenario.current_time_index,
                        sdc_track_index=scenario.sdc_track_index)
    msg.timestamps_seconds.extend(scenario.timestamps_seconds.tolist())
    _encode_tracks(scenario.tracks, msg)
    msg.objects_of_interest.extend(scenario.objects_of_interest.tolist())
    for required in scenario.tracks_to_predict:
        msg.tracks_to_predict.add(track_index=required.track_index,
                                  difficulty=required.difficulty)
    for feature in scenario.map_features:
        _encode_feature(feature, msg.map_features.add(id=feature.id))
    _encode_signals(scenario.signals, msg)
    _encode_lidar(scenario, msg)
    return msg.SerializeToString()


def _encode_tracks(tracks: Tracks, msg) -> None:
    num_agents, num_steps = tracks.valid.shape
    flat = tracks.states.reshape(num_agents * num_steps, len(STATE_FIELDS))  # (A*T, 9)
    cols = {c: flat[:, j] for j, c in enumerate(_STATE_COLUMNS)}
    cols["valid"] = tracks.valid.reshape(-1).astype(np.uint8)
    blobs = wire.encode_flat(cols, wire.OBJECT_STATE_LAYOUT)  # A*T messages
    for i in range(num_agents):
        track = msg.tracks.add(id=int(tracks.ids[i]), object_type=int(tracks.object_types[i]))
        track.states.extend(blobs[i * num_steps:(i + 1) * num_steps])


def _encode_points(points: np.ndarray) -> list[bytes]:
    return wire.encode_flat({"x": points[:, 0], "y": points[:, 1], "z": points[:, 2]},
                            wire.MAP_POINT_LAYOUT)


def _encode_feature(feature, out) -> None:
    if isinstance(feature, LaneCenter):
        lane = out.lane
        lane.type, lane.speed_limit_mph = feature.lane_type, feature.speed_limit_mph
        lane.interpolating = feature.interpolating
        lane.polyline.extend(_encode_points(feature.polyline))
        lane.entry_lanes.extend(feature.entry_lanes.tolist())
        lane.exit_lanes.extend(feature.exit_lanes.tolist())
        for neighbors, field in ((feature.left_neighbors, lane.left_neighbors),
                                 (feature.right_neighbors, lane.right_neighbors)):
            for n in neighbors:
                item = field.add(feature_id=n.feature_id, self_start_index=n.self_start_index,
                                 self_end_index=n.self_end_index,
                                 neighbor_start_index=n.neighbor_start_index,
                                 neighbor_end_index=n.neighbor_end_index)
                for b in n.boundaries:
                    item.boundaries.add(**vars(b))
        for b in feature.left_boundaries:
            lane.left_boundaries.add(**vars(b))
        for b in feature.right_boundaries:
            lane.right_boundaries.add(**vars(b))
    elif isinstance(feature, (RoadLine, RoadEdge)):
        part = out.road_line if isinstance(feature, RoadLine) else out.road_edge
        part.type = feature.line_type if isinstance(feature, RoadLine) else feature.edge_type
        part.polyline.extend(_encode_points(feature.polyline))
    elif isinstance(feature, StopSign):
        x, y, z = feature.position.tolist()
        out.stop_sign.position.x, out.stop_sign.position.y, out.stop_sign.position.z = x, y, z
        out.stop_sign.lane.extend(feature.lanes.tolist())
    else:  # Crosswalk, SpeedBump, Driveway
        part = getattr(out, MAP_FEATURE_KINDS[type(feature)])
        part.polygon.extend(_encode_points(feature.polygon))


def _encode_signals(signals: SignalStates, msg) -> None:
    steps = [msg.dynamic_map_states.add() for _ in range(signals.num_steps)]
    for t, lane, state, (x, y, z) in zip(signals.step.tolist(), signals.lane_id.tolist(),
                                         signals.state.tolist(), signals.stop_point.tolist(),
                                         strict=True):
        item = steps[t].lane_states.add(lane=lane, state=state)
        item.stop_point.x, item.stop_point.y, item.stop_point.z = x, y, z


def _encode_lidar(scenario: Scenario, msg) -> None:
    """Field 12 and ``mgtr_lidar_sweep`` (the inverse of ``_decode_lidar``): frames read from a
    file (or made with earlier sweeps by the simulator) go back unchanged, else a sweep with a
    range-image geometry becomes field 12; such a sweep's labels are stored alone (its points
    are in field 12), any other labelled sweep as points (our older layout)."""
    sweep, frames = scenario.lidar, scenario.compressed_frame_laser_data
    ours = sweep is not None and sweep.geometry is not None   # its points are in field 12
    msg.compressed_frame_laser_data.extend(
        frames if frames or not ours else womd_lidar.encode_frames(scenario))
    if sweep is None or not sweep.labelled:
        return
    out = msg.mgtr_lidar_sweep
    out.labels = np.ascontiguousarray(sweep.labels, np.uint8).tobytes()
    out.time_index, out.num_points = sweep.time_index, len(sweep.points)
    if ours:
        out.range_image_laser = womd_lidar.LaserName.TOP
    else:
        out.points_xyzi = np.ascontiguousarray(sweep.points, "<f4").tobytes()
        out.sensor_to_world.extend(sweep.sensor_to_world.reshape(-1).tolist())
