"""The older WOMD ``tf.Example`` layout -> ``mgtr_ref.scenario.Scenario``.

Before ``Scenario`` protos, WOMD shipped each scene as a ``tf.train.Example`` of fixed-size
arrays: 128 agent rows (``state/past|current|future/<field>``: 10 + 1 + 80 steps), up to 20,000
map points (``roadgraph_samples/{xyz,dir,type,id,valid}``) and 16 traffic-signal slots per step
(``traffic_light_state/past|current|future/{state,id,x,y,z,valid}``). This module reads that
layout into the same container as the ``Scenario`` reader, so everything downstream is shared.

What the layout cannot give back: lane connectivity, neighbours, boundaries and speed limits
(absent, left empty), and map points beyond the 20,000-point cap (dropped by Waymo). Agent
rows that are never valid are padding and are dropped; ``tracks_to_predict`` and the SDC index
are renumbered to the kept rows.

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import numpy as np
from google.protobuf.message import DecodeError

from mgtr_ref.io.womd_schema import ExampleProto
from mgtr_ref.io.womd_scenario import FieldError, check_scenario
from mgtr_ref.scenario import (Crosswalk, Driveway, LaneCenter, RequiredPrediction, RoadEdge,
                               RoadLine, Scenario, SignalStates, SpeedBump, StopSign, Tracks)

# tf.Example field of each column of Tracks.states (scenario.STATE_FIELDS order).
_STATE_KEYS = ("x", "y", "z", "length", "width", "height", "bbox_yaw", "velocity_x", "velocity_y")
_PARTS = ("past", "current", "future")
# roadgraph_samples/type -> (feature class, offset turning the sample type into the enum value)
_ROADGRAPH_TYPES = {**{t: (LaneCenter, 0) for t in (0, 1, 2, 3)},
                    **{t: (RoadLine, 5) for t in range(6, 14)},
                    **{t: (RoadEdge, 14) for t in (15, 16)},
                    17: (StopSign, 0), 18: (Crosswalk, 0), 19: (SpeedBump, 0), 20: (Driveway, 0)}


def is_tf_example(data: bytes) -> bool:
    """True when ``data`` is a ``tf.train.Example`` in the WOMD motion layout."""
    try:
        return "state/current/x" in ExampleProto.FromString(data).features.feature
    except DecodeError:
        return False


def decode_tf_example(data: bytes) -> Scenario:
    """Parse one WOMD ``tf.Example`` record into a checked ``Scenario``.

    A record whose fields disagree (lengths that do not fit 128 agents x steps, a feature of
    the wrong kind, a scenario id that is not text) is a ``FieldError``, like a missing
    field, so that ``--skip-corrupt`` skips it and the error names the record."""
    try:
        return _decode_tf_example(data)
    except FieldError:
        raise
    except (ValueError, IndexError, TypeError, KeyError, AttributeError,
            UnicodeDecodeError) as error:
        raise FieldError("<tf.Example>", f"inconsistent fields ({type(error).__name__}: "
                         f"{str(error)[:160]})") from None


def _decode_tf_example(data: bytes) -> Scenario:
    try:
        features = ExampleProto.FromString(data).features.feature
    except DecodeError as error:
        raise FieldError("<message>", f"not a tf.Example proto ({error})") from None

    def column(key: str) -> np.ndarray:
        if key not in features:
            raise FieldError(key, "missing from the tf.Example")
        value = features[key]
        return np.array(getattr(value, value.WhichOneof("data")).value)

    ids = column("state/id")  # (rows,) float ids, one per agent row
    rows = len(ids)

    def steps(field: str) -> np.ndarray:  # (rows, 91): past, current and future side by side
        parts = [column(f"state/{part}/{field}") for part in _PARTS]
        return np.concatenate([p.reshape(rows, -1) for p in parts], axis=1)

    valid_all = steps("valid") > 0  # (128, L)
    keep = np.flatnonzero(valid_all.any(axis=1))  # (A,) rows that are ever valid
    renumber = {int(row): i for i, row in enumerate(keep)}
    states = np.stack([steps(k) for k in _STATE_KEYS], axis=-1)[keep].astype(np.float64)
    tracks = Tracks(ids=ids[keep].astype(np.int32),
                    object_types=column("state/type")[keep].astype(np.int32),
                    states=states, valid=valid_all[keep])  # states: (A, L, 9)
    micros = steps("timestamp_micros").max(axis=0)  # (L,) per step, over agents
    difficulty = column("state/difficulty_level")  # (128,)
    to_predict = [RequiredPrediction(renumber[int(r)], int(difficulty[r]))
                  for r in np.flatnonzero(column("state/tracks_to_predict") > 0) if r in renumber]
    sdc_rows = [renumber[int(r)] for r in np.flatnonzero(column("state/is_sdc") > 0)
                if r in renumber]
    interest = column("state/objects_of_interest") > 0
    scenario = Scenario(
        scenario_id=column("scenario/id")[0].decode(), timestamps_seconds=micros / 1e6,
        current_time_index=len(column("state/past/x")) // rows,
        tracks=tracks, sdc_track_index=sdc_rows[0] if sdc_rows else -1,
        tracks_to_predict=to_predict,
        objects_of_interest=ids[interest].astype(np.int32),
        map_features=_roadgraph(column), signals=_signals(column))
    check_scenario(scenario)
    return scenario


def _roadgraph(column) -> list:
    """Group the valid roadgraph samples by id (in order of appearance) into map features."""
    valid = column("roadgraph_samples/valid").reshape(-1) > 0
    xyz = column("roadgraph_samples/xyz").reshape(-1, 3)[valid].astype(np.float64)  # (N, 3)
    ids = column("roadgraph_samples/id").reshape(-1)[valid]  # (N,)
    kinds = column("roadgraph_samples/type").reshape(-1)[valid]  # (N,)
    unique_ids, first = np.unique(ids, return_index=True)
    features = []
    for feature_id in unique_ids[np.argsort(first)]:
        points = xyz[ids == feature_id]  # (n, 3)
        sample_type = int(kinds[ids == feature_id][0])
        if sample_type not in _ROADGRAPH_TYPES:
            raise FieldError("roadgraph_samples/type", f"unknown type {sample_type} for map "
                             f"feature {int(feature_id)}")
        kind, offset = _ROADGRAPH_TYPES[sample_type]
        fid = int(feature_id)
        if kind is LaneCenter:
            features.append(LaneCenter(id=fid, polyline=points, lane_type=sample_type))
        elif kind is RoadLine:
            features.append(RoadLine(id=fid, polyline=points, line_type=sample_type - offset))
        elif kind is RoadEdge:
            features.append(RoadEdge(id=fid, polyline=points, edge_type=sample_type - offset))
        elif kind is StopSign:
            features.append(StopSign(id=fid, position=points[0].copy()))
        else:
            features.append(kind(id=fid, polygon=points))
    return features


def _signals(column) -> SignalStates:
    """Traffic-signal slots of every step -> flattened ``SignalStates``."""
    def stacked(field: str) -> np.ndarray:  # (T, 16)
        parts = [column(f"traffic_light_state/{part}/{field}") for part in _PARTS]
        return np.concatenate([p.reshape(-1, 16) for p in parts], axis=0)

    valid = stacked("valid") > 0  # (T, 16)
    step, slot = np.nonzero(valid)  # (S,), (S,) in step order
    stop = np.stack([stacked(c)[step, slot] for c in "xyz"], axis=-1).astype(np.float64)  # (S, 3)
    return SignalStates(num_steps=len(valid), step=step.astype(np.int32),
                        lane_id=stacked("id")[step, slot].astype(np.int64),
                        state=stacked("state")[step, slot].astype(np.int32),
                        stop_point=stop.reshape(-1, 3))
