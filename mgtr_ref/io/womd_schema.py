"""The WOMD protobuf schema, written by this project from the public field numbers.

The Waymo Open Motion Dataset stores each scene as a ``Scenario`` protocol-buffer message
(``scenario.proto`` and ``map.proto`` of the official repository). We do not depend on
TensorFlow or on the official generated code: the tables below restate the *public field
numbers* (see ``book/reference.md``, sections 3-5) and are turned into
message classes of the ``protobuf`` package at import time.

Three schemas live here, with one message of our own:

* ``Scenario`` and everything under it (the current WOMD layout);
* ``Example`` (the ``tf.train.Example`` container of the older WOMD ``tf.Example`` files);
* ``MotionChallengeSubmission`` (``motion_submission.proto``: a challenge submission);
* ``MgtrLidarSweep`` (inside the first): this project's own message for a labelled LiDAR
  point cloud, stored in ``Scenario`` under the otherwise unused field number
  ``MGTR_LIDAR_FIELD``. Official parsers keep it as an unknown field and ignore it, so files
  stay valid WOMD.

Deviations from the paper: none (the paper does not describe file formats).
WOMD-LiDAR range images (field 12, ``compressed_frame_laser_data``) are read and written by
``mgtr_ref.io.womd_lidar``; our per-point labels, which WOMD-LiDAR does not carry, live in
field ``MGTR_LIDAR_FIELD`` (see ``book/deviations.md``, row 1).
"""
from __future__ import annotations

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

# Scenario field number of our labelled LiDAR sweep (not used by any WOMD release).
MGTR_LIDAR_FIELD = 1000
# Small fixed-field messages that occur by the ten thousand in a scene (map points, agent
# states). Where they are *repeated*, the schema declares them as ``bytes``: protobuf then hands
# us each element's serialized bytes, and ``mgtr_ref.io.wire`` decodes them all at once with
# NumPy instead of one Python object per point. The wire format is the same, so the files are
# ordinary WOMD files.
FLAT_MESSAGES = ("MapPoint", "ObjectState")

_F = descriptor_pb2.FieldDescriptorProto
# Short names for the field kinds used in the tables below.
_KINDS = {
    "double": _F.TYPE_DOUBLE, "float": _F.TYPE_FLOAT, "int32": _F.TYPE_INT32,
    "int64": _F.TYPE_INT64, "bool": _F.TYPE_BOOL, "string": _F.TYPE_STRING,
    "bytes": _F.TYPE_BYTES, "uint32": _F.TYPE_UINT32, "sint64": _F.TYPE_SINT64,
}

# message -> [(field name, number, "optional" | "repeated" | "packed", kind or message name)].
# Enums are declared as int32: the numeric values are what the project works with
# (their names live in ``mgtr_ref.scenario``), and unknown future values survive a read.
_WOMD_MESSAGES: dict[str, list[tuple[str, int, str, str]]] = {
    "MapPoint": [("x", 1, "optional", "double"), ("y", 2, "optional", "double"),
                 ("z", 3, "optional", "double")],
    "BoundarySegment": [("lane_start_index", 1, "optional", "int32"),
                        ("lane_end_index", 2, "optional", "int32"),
                        ("boundary_feature_id", 3, "optional", "int64"),
                        ("boundary_type", 4, "optional", "int32")],
    "LaneNeighbor": [("feature_id", 1, "optional", "int64"),
                     ("self_start_index", 2, "optional", "int32"),
                     ("self_end_index", 3, "optional", "int32"),
                     ("neighbor_start_index", 4, "optional", "int32"),
                     ("neighbor_end_index", 5, "optional", "int32"),
                     ("boundaries", 6, "repeated", "BoundarySegment")],
    "LaneCenter": [("speed_limit_mph", 1, "optional", "double"),
                   ("type", 2, "optional", "int32"),
                   ("interpolating", 3, "optional", "bool"),
                   ("polyline", 8, "repeated", "MapPoint"),
                   ("entry_lanes", 9, "packed", "int64"),
                   ("exit_lanes", 10, "packed", "int64"),
                   ("left_neighbors", 11, "repeated", "LaneNeighbor"),
                   ("right_neighbors", 12, "repeated", "LaneNeighbor"),
                   ("left_boundaries", 13, "repeated", "BoundarySegment"),
                   ("right_boundaries", 14, "repeated", "BoundarySegment")],
    "RoadEdge": [("type", 1, "optional", "int32"), ("polyline", 2, "repeated", "MapPoint")],
    "RoadLine": [("type", 1, "optional", "int32"), ("polyline", 2, "repeated", "MapPoint")],
    "StopSign": [("lane", 1, "packed", "int64"), ("position", 2, "optional", "MapPoint")],
    "Crosswalk": [("polygon", 1, "repeated", "MapPoint")],
    "SpeedBump": [("polygon", 1, "repeated", "MapPoint")],
    "Driveway": [("polygon", 1, "repeated", "MapPoint")],
    "MapFeature": [("id", 1, "optional", "int64"),
                   ("lane", 3, "oneof", "LaneCenter"), ("road_line", 4, "oneof", "RoadLine"),
                   ("road_edge", 5, "oneof", "RoadEdge"), ("stop_sign", 7, "oneof", "StopSign"),
                   ("crosswalk", 8, "oneof", "Crosswalk"),
                   ("speed_bump", 9, "oneof", "SpeedBump"),
                   ("driveway", 10, "oneof", "Driveway")],
    "TrafficSignalLaneState": [("lane", 1, "optional", "int64"),
                               ("state", 2, "optional", "int32"),
                               ("stop_point", 3, "optional", "MapPoint")],
    "DynamicMapState": [("lane_states", 1, "repeated", "TrafficSignalLaneState")],
    "ObjectState": [("center_x", 2, "optional", "double"), ("center_y", 3, "optional", "double"),
                    ("center_z", 4, "optional", "double"), ("length", 5, "optional", "float"),
                    ("width", 6, "optional", "float"), ("height", 7, "optional", "float"),
                    ("heading", 8, "optional", "float"), ("velocity_x", 9, "optional", "float"),
                    ("velocity_y", 10, "optional", "float"), ("valid", 11, "optional", "bool")],
    "Track": [("id", 1, "optional", "int32"), ("object_type", 2, "optional", "int32"),
              ("states", 3, "repeated", "ObjectState")],
    "RequiredPrediction": [("track_index", 1, "optional", "int32"),
                           ("difficulty", 2, "optional", "int32")],
    # WOMD-LiDAR (compressed_lidar.proto and dataset.proto of the official repository).
    "Transform": [("transform", 1, "repeated", "double")],          # 4x4 row-major
    "LaserCalibration": [("name", 1, "optional", "int32"),
                         ("beam_inclinations", 2, "repeated", "double"),
                         ("beam_inclination_min", 3, "optional", "double"),
                         ("beam_inclination_max", 4, "optional", "double"),
                         ("extrinsic", 5, "optional", "Transform")],
    "DeltaEncodingMetadata": [("shape", 1, "repeated", "int32"),      # [H, W, C]
                              ("quant_precision", 2, "repeated", "float")],
    "DeltaEncodedData": [("residual", 1, "packed", "sint64"),
                         ("mask", 2, "packed", "uint32"),
                         ("metadata", 3, "optional", "DeltaEncodingMetadata")],
    "CompressedRangeImage": [("range_image_delta_compressed", 1, "optional", "bytes"),
                             ("range_image_pose_delta_compressed", 4, "optional", "bytes")],
    "CompressedLaser": [("name", 1, "optional", "int32"),
                        ("ri_return1", 2, "optional", "CompressedRangeImage"),
                        ("ri_return2", 3, "optional", "CompressedRangeImage")],
    "CompressedFrameLaserData": [("lasers", 1, "repeated", "CompressedLaser"),
                                 ("laser_calibrations", 2, "repeated", "LaserCalibration"),
                                 ("pose", 3, "optional", "Transform")],
    # Our extension. Files written since WOMD-LiDAR support hold the points in field 12 and
    # here only their labels (``range_image_laser`` names the laser whose first return they
    # label, point for point); older files hold the points here (``points_xyzi``).
    "MgtrLidarSweep": [("points_xyzi", 1, "optional", "bytes"),   # little-endian float32 (N, 4)
                       ("labels", 2, "optional", "bytes"),        # uint8 (N,)
                       ("sensor_to_world", 3, "packed", "double"),  # 4x4 row-major
                       ("time_index", 4, "optional", "int32"),
                       ("num_points", 5, "optional", "int32"),
                       ("range_image_laser", 6, "optional", "int32")],
    "Scenario": [("timestamps_seconds", 1, "packed", "double"),
                 ("tracks", 2, "repeated", "Track"),
                 ("objects_of_interest", 4, "packed", "int32"),
                 ("scenario_id", 5, "optional", "string"),
                 ("sdc_track_index", 6, "optional", "int32"),
                 ("dynamic_map_states", 7, "repeated", "DynamicMapState"),
                 ("map_features", 8, "repeated", "MapFeature"),
                 ("current_time_index", 10, "optional", "int32"),
                 ("tracks_to_predict", 11, "repeated", "RequiredPrediction"),
                 # WOMD-LiDAR frames, kept as serialized CompressedFrameLaserData messages
                 # (decoded by mgtr_ref.io.womd_lidar only when their points are needed).
                 ("compressed_frame_laser_data", 12, "repeated", "bytes"),
                 ("mgtr_lidar_sweep", MGTR_LIDAR_FIELD, "optional", "MgtrLidarSweep")],
}

# The tf.train.Example container (feature.proto / example.proto of TensorFlow, public numbers).
_EXAMPLE_MESSAGES: dict[str, list[tuple[str, int, str, str]]] = {
    "BytesList": [("value", 1, "repeated", "bytes")],
    "FloatList": [("value", 1, "packed", "float")],
    "Int64List": [("value", 1, "packed", "int64")],
    "Feature": [("bytes_list", 1, "oneof", "BytesList"), ("float_list", 2, "oneof", "FloatList"),
                ("int64_list", 3, "oneof", "Int64List")],
    "Features": [("feature", 1, "map", "Feature")],
    "Example": [("features", 1, "optional", "Features")],
}

# The motion-challenge submission (motion_submission.proto of the official repository, public
# field numbers). Trajectory coordinates are packed floats, 16 steps at 2 Hz.
_SUBMISSION_MESSAGES: dict[str, list[tuple[str, int, str, str]]] = {
    "Trajectory": [("center_x", 2, "packed", "float"), ("center_y", 3, "packed", "float")],
    "ScoredTrajectory": [("trajectory", 1, "optional", "Trajectory"),
                         ("confidence", 2, "optional", "float")],
    "SingleObjectPrediction": [("object_id", 1, "optional", "int32"),
                               ("trajectories", 2, "repeated", "ScoredTrajectory")],
    "PredictionSet": [("predictions", 1, "repeated", "SingleObjectPrediction")],
    "ChallengeScenarioPredictions": [("scenario_id", 1, "optional", "string"),
                                     ("single_predictions", 2, "optional", "PredictionSet")],
    "MotionChallengeSubmission": [("scenario_predictions", 1, "repeated",
                                   "ChallengeScenarioPredictions"),
                                  ("submission_type", 2, "optional", "int32"),
                                  ("account_name", 3, "optional", "string"),
                                  ("unique_method_name", 4, "optional", "string"),
                                  ("authors", 5, "repeated", "string"),
                                  ("affiliation", 6, "optional", "string"),
                                  ("description", 7, "optional", "string"),
                                  ("method_link", 8, "optional", "string"),
                                  ("uses_lidar_data", 9, "optional", "bool"),
                                  ("uses_camera_data", 10, "optional", "bool"),
                                  ("uses_public_model_pretraining", 11, "optional", "bool"),
                                  ("num_model_parameters", 12, "optional", "string"),
                                  ("public_model_names", 13, "repeated", "string")],
}


def _add_field(msg: descriptor_pb2.DescriptorProto, package: str, name: str, number: int,
               label: str, kind: str) -> None:
    """Append one field to ``msg`` from a row of the tables above."""
    if label == "repeated" and kind in FLAT_MESSAGES:
        kind = "bytes"  # same wire format (length-delimited); decoded by ``mgtr_ref.io.wire``
    field = msg.field.add(name=name, number=number)
    field.label = _F.LABEL_REPEATED if label in ("repeated", "packed", "map") else _F.LABEL_OPTIONAL
    if label == "packed":
        field.options.packed = True
    if label == "oneof":
        if not msg.oneof_decl:
            msg.oneof_decl.add(name="data")
        field.oneof_index = 0
    if label == "map":  # map<string, kind>: a nested entry message, as protoc would make it
        entry = msg.nested_type.add(name=name.capitalize() + "Entry")
        entry.options.map_entry = True
        _add_field(entry, package, "key", 1, "optional", "string")
        _add_field(entry, package, "value", 2, "optional", kind)
        field.type, field.type_name = _F.TYPE_MESSAGE, f".{package}.{msg.name}.{entry.name}"
    elif kind in _KINDS:
        field.type = _KINDS[kind]
    else:
        field.type, field.type_name = _F.TYPE_MESSAGE, f".{package}.{kind}"


def _build(package: str, messages: dict[str, list[tuple[str, int, str, str]]]) -> dict:
    """Register ``messages`` in a private descriptor pool and return their classes by name."""
    file_proto = descriptor_pb2.FileDescriptorProto(
        name=f"{package.replace('.', '/')}.proto", package=package, syntax="proto2")
    for name, fields in messages.items():
        msg = file_proto.message_type.add(name=name)
        for field in fields:
            _add_field(msg, package, *field)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file_proto)
    return {name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{package}.{name}"))
            for name in messages}


_WOMD = _build("mgtr_ref.womd", _WOMD_MESSAGES)
_TFEX = _build("mgtr_ref.tfexample", _EXAMPLE_MESSAGES)
_SUBMISSION = _build("mgtr_ref.womd_submission", _SUBMISSION_MESSAGES)

ScenarioProto = _WOMD["Scenario"]
FrameLaserDataProto = _WOMD["CompressedFrameLaserData"]
DeltaEncodedDataProto = _WOMD["DeltaEncodedData"]
MapPointProto = _WOMD["MapPoint"]
ObjectStateProto = _WOMD["ObjectState"]
ExampleProto = _TFEX["Example"]
SubmissionProto = _SUBMISSION["MotionChallengeSubmission"]
