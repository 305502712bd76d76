"""The scene container every other module reads: one WOMD ``Scenario``, as typed NumPy arrays.

Paper: Sec. IV-A ("Dataset"). MGTR is trained and evaluated on WOMD-LiDAR, whose scenes are
WOMD ``Scenario`` messages (9.1 s at 10 Hz: 11 history steps including "now" and 80 future
steps) plus a LiDAR sweep. This module holds such a scene in memory; ``mgtr_ref.io`` reads and
writes it, ``mgtr_ref.viz`` draws it.

Symbols used in shapes (defined once here):
``A`` tracks (agents), ``L`` time steps of the scene (91 in WOMD; ``T`` is kept for the
paper's 80 future steps), ``N`` points of one polyline or sweep, ``S`` traffic-signal lane
states summed over all steps.

Taught in notebook 01 (``notebooks/01_scenes.ipynb``).

Deviations from the paper: none. The LiDAR sweep is held as a labelled point cloud
(``LidarSweep``); a simulated sweep also keeps its range-image layout
(``RangeImageGeometry``), which is how ``mgtr_ref.io`` stores it in WOMD-LiDAR's field 12
(see ``book/deviations.md``, row 1).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Union

import numpy as np


class ObjectType(IntEnum):
    """``Track.ObjectType`` of ``scenario.proto``."""
    UNSET = 0
    VEHICLE = 1
    PEDESTRIAN = 2
    CYCLIST = 3
    OTHER = 4


class LaneType(IntEnum):
    """``LaneCenter.LaneType`` of ``map.proto``."""
    UNDEFINED = 0
    FREEWAY = 1
    SURFACE_STREET = 2
    BIKE_LANE = 3


class RoadLineType(IntEnum):
    """``RoadLine.RoadLineType`` of ``map.proto``."""
    UNKNOWN = 0
    BROKEN_SINGLE_WHITE = 1
    SOLID_SINGLE_WHITE = 2
    SOLID_DOUBLE_WHITE = 3
    BROKEN_SINGLE_YELLOW = 4
    BROKEN_DOUBLE_YELLOW = 5
    SOLID_SINGLE_YELLOW = 6
    SOLID_DOUBLE_YELLOW = 7
    PASSING_DOUBLE_YELLOW = 8


class RoadEdgeType(IntEnum):
    """``RoadEdge.RoadEdgeType`` of ``map.proto``."""
    UNKNOWN = 0
    BOUNDARY = 1
    MEDIAN = 2


class SignalState(IntEnum):
    """``TrafficSignalLaneState.State`` of ``map.proto``."""
    UNKNOWN = 0
    ARROW_STOP = 1
    ARROW_CAUTION = 2
    ARROW_GO = 3
    STOP = 4
    CAUTION = 5
    GO = 6
    FLASHING_STOP = 7
    FLASHING_CAUTION = 8


class Difficulty(IntEnum):
    """``RequiredPrediction.DifficultyLevel`` of ``scenario.proto``."""
    NONE = 0
    LEVEL_1 = 1
    LEVEL_2 = 2


class LidarClass(IntEnum):
    """Waymo's LiDAR semantic-segmentation classes (22 classes plus UNDEFINED)."""
    UNDEFINED = 0
    CAR = 1
    TRUCK = 2
    BUS = 3
    OTHER_VEHICLE = 4
    MOTORCYCLIST = 5
    BICYCLIST = 6
    PEDESTRIAN = 7
    SIGN = 8
    TRAFFIC_LIGHT = 9
    POLE = 10
    CONSTRUCTION_CONE = 11
    BICYCLE = 12
    MOTORCYCLE = 13
    BUILDING = 14
    VEGETATION = 15
    TREE_TRUNK = 16
    CURB = 17
    ROAD = 18
    LANE_MARKER = 19
    OTHER_GROUND = 20
    WALKABLE = 21
    SIDEWALK = 22


# Columns of ``Tracks.states``, in this order (the ``ObjectState`` fields except ``valid``).
STATE_FIELDS = ("x", "y", "z", "length", "width", "height", "heading", "vx", "vy")
# The same columns by name, for indexing: ``states[..., STATE_XY]``, ``[..., STATE_HEADING]``.
STATE_XY, STATE_XYZ, STATE_SIZE = slice(0, 2), slice(0, 3), slice(3, 6)
STATE_HEADING, STATE_VELOCITY = 6, slice(7, 9)
assert [STATE_FIELDS[i] for i in (*range(9)[STATE_XYZ], *range(9)[STATE_SIZE], STATE_HEADING,
                                  *range(9)[STATE_VELOCITY])] == list(STATE_FIELDS)


@dataclass(eq=False)
class Tracks:
    """Every agent of a scene over all time steps.

    ids:          (A,) int32, WOMD track ids.
    object_types: (A,) int32, ``ObjectType`` values.
    states:       (A, L, 9) float64, columns ``STATE_FIELDS``; x, y, z in metres (world frame),
                  box sizes in metres, heading in radians (CCW from +x), velocities in m/s.
                  Invalid steps hold whatever the file holds (WOMD: zeros; tf.Example: -1).
                  WOMD stores x, y, z as doubles and the rest as floats, so the columns from
                  ``length`` on are rounded to float32 values here: a write then a read gives
                  back exactly the same numbers.
    valid:        (A, L) bool.
    """
    ids: np.ndarray
    object_types: np.ndarray
    states: np.ndarray
    valid: np.ndarray

    def __post_init__(self) -> None:
        num_agents = len(self.ids)
        assert self.object_types.shape == (num_agents,), self.object_types.shape
        assert self.states.ndim == 3 and self.states.shape[0] == num_agents, self.states.shape
        assert self.states.shape[2] == len(STATE_FIELDS), self.states.shape
        assert self.valid.shape == self.states.shape[:2], (self.valid.shape, self.states.shape)
        self.states = np.array(self.states, np.float64)  # own copy, (A, L, 9)
        self.states[..., 3:] = self.states[..., 3:].astype(np.float32)  # WOMD float fields
        self.valid = np.asarray(self.valid, bool)

    def __len__(self) -> int:
        return len(self.ids)

    def field(self, name: str) -> np.ndarray:
        """One column of ``states`` by name, e.g. ``tracks.field("heading")`` -> (A, L)."""
        return self.states[..., STATE_FIELDS.index(name)]


@dataclass(eq=False)
class BoundarySegment:
    """A stretch of a lane bounded by one road line or edge (``map.proto`` BoundarySegment)."""
    lane_start_index: int
    lane_end_index: int
    boundary_feature_id: int
    boundary_type: int  # RoadLineType


@dataclass(eq=False)
class LaneNeighbor:
    """A lane beside this one over an index range (``map.proto`` LaneNeighbor)."""
    feature_id: int
    self_start_index: int
    self_end_index: int
    neighbor_start_index: int
    neighbor_end_index: int
    boundaries: list[BoundarySegment] = field(default_factory=list)


@dataclass(eq=False)
class LaneCenter:
    """A lane centre line. polyline: (N, 3) float64 x, y, z in metres."""
    id: int
    polyline: np.ndarray
    lane_type: int = LaneType.SURFACE_STREET
    speed_limit_mph: float = 0.0
    interpolating: bool = False
    entry_lanes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    exit_lanes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    left_neighbors: list[LaneNeighbor] = field(default_factory=list)
    right_neighbors: list[LaneNeighbor] = field(default_factory=list)
    left_boundaries: list[BoundarySegment] = field(default_factory=list)
    right_boundaries: list[BoundarySegment] = field(default_factory=list)


@dataclass(eq=False)
class RoadLine:
    """A painted line. polyline: (N, 3) float64."""
    id: int
    polyline: np.ndarray
    line_type: int = RoadLineType.UNKNOWN


@dataclass(eq=False)
class RoadEdge:
    """A kerb or median edge. polyline: (N, 3) float64."""
    id: int
    polyline: np.ndarray
    edge_type: int = RoadEdgeType.UNKNOWN


@dataclass(eq=False)
class StopSign:
    """A stop sign. position: (3,) float64; lanes: (L,) int64 ids of the lanes it controls."""
    id: int
    position: np.ndarray
    lanes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


@dataclass(eq=False)
class Crosswalk:
    """A crosswalk area. polygon: (N, 3) float64, closed (last vertex joins the first)."""
    id: int
    polygon: np.ndarray


@dataclass(eq=False)
class SpeedBump:
    """A speed bump area. polygon: (N, 3) float64."""
    id: int
    polygon: np.ndarray


@dataclass(eq=False)
class Driveway:
    """A driveway area. polygon: (N, 3) float64."""
    id: int
    polygon: np.ndarray


MapFeature = Union[LaneCenter, RoadLine, RoadEdge, StopSign, Crosswalk, SpeedBump, Driveway]
# Map-feature kind names as WOMD's ``MapFeature`` oneof spells them, in proto field order.
MAP_FEATURE_KINDS = {LaneCenter: "lane", RoadLine: "road_line", RoadEdge: "road_edge",
                     StopSign: "stop_sign", Crosswalk: "crosswalk", SpeedBump: "speed_bump",
                     Driveway: "driveway"}


def feature_points(feature: MapFeature) -> np.ndarray:
    """The (N, 3) points of any map feature (a stop sign gives its one position)."""
    if isinstance(feature, StopSign):
        return feature.position[None, :]  # (1, 3)
    return feature.polygon if hasattr(feature, "polygon") else feature.polyline


@dataclass(eq=False)
class SignalStates:
    """Traffic-signal states of every step, flattened (``dynamic_map_states``).

    num_steps:  number of ``DynamicMapState`` entries (one per timestamp in WOMD).
    step:       (S,) int32, the step each lane state belongs to (non-decreasing).
    lane_id:    (S,) int64, id of the controlled lane.
    state:      (S,) int32, ``SignalState`` values.
    stop_point: (S, 3) float64, where traffic stops for this signal.
    """
    num_steps: int
    step: np.ndarray
    lane_id: np.ndarray
    state: np.ndarray
    stop_point: np.ndarray

    def __post_init__(self) -> None:
        count = len(self.step)
        assert self.lane_id.shape == (count,) and self.state.shape == (count,)
        assert self.stop_point.shape == (count, 3), self.stop_point.shape

    def at(self, t: int) -> np.ndarray:
        """Indices of the lane states of step ``t``."""
        return np.flatnonzero(self.step == t)


@dataclass(eq=False)
class RangeImageGeometry:
    """Where each pixel of a spinning LiDAR's range image looks, in WOMD's conventions.

    A range image has one row per laser beam and one column per firing azimuth; a pixel holds
    the range of that ray's return (0: no return). WOMD fixes the geometry like this
    (``book/womd_lidar.md``):

    * row ``r`` looks at inclination ``beam_inclinations[H - 1 - r]`` (the top row is the
      highest beam);
    * column ``c`` looks at azimuth ``pi * (1 - (2c + 1) / W)`` in the *vehicle* frame
      (column 0 just left of straight back, turning clockwise seen from above), which is
      ``azimuth_correction`` less in the sensor frame.

    beam_inclinations: (H,) float64 radians, ascending (as WOMD's ``LaserCalibration`` stores).
    width:             W, firings per revolution.
    extrinsic:         (4, 4) float64 sensor -> vehicle.
    frame_pose:        (4, 4) float64 vehicle -> world at the sweep (WOMD's frame ``pose``).
    """
    beam_inclinations: np.ndarray
    width: int
    extrinsic: np.ndarray
    frame_pose: np.ndarray

    def __post_init__(self) -> None:
        assert self.beam_inclinations.ndim == 1 and len(self.beam_inclinations) > 0
        assert self.extrinsic.shape == (4, 4) and self.frame_pose.shape == (4, 4)

    @property
    def height(self) -> int:
        return len(self.beam_inclinations)

    @property
    def azimuth_correction(self) -> float:
        """Yaw of the sensor in the vehicle frame (radians)."""
        return float(np.arctan2(self.extrinsic[1, 0], self.extrinsic[0, 0]))

    def row_inclinations(self) -> np.ndarray:
        """(H,) inclination of each row, top row first."""
        return self.beam_inclinations[::-1]

    def column_azimuths(self) -> np.ndarray:
        """(W,) sensor-frame azimuth of each column."""
        column = np.arange(self.width, dtype=np.float64)
        return np.pi * (1.0 - (2.0 * column + 1.0) / self.width) - self.azimuth_correction

    def directions(self) -> np.ndarray:
        """(H, W, 3) unit ray directions in the sensor frame (x forward, z up)."""
        inclination = self.row_inclinations()[:, None]   # (H, 1)
        azimuth = self.column_azimuths()[None, :]        # (1, W)
        return np.stack(np.broadcast_arrays(np.cos(azimuth) * np.cos(inclination),
                                            np.sin(azimuth) * np.cos(inclination),
                                            np.sin(inclination)), axis=-1)

    @property
    def sensor_to_world(self) -> np.ndarray:
        return self.frame_pose @ self.extrinsic


@dataclass(eq=False)
class LidarSweep:
    """One labelled LiDAR sweep.

    points:          (N, 4) float32 x, y, z (metres, sensor frame) and intensity.
    labels:          (N,) uint8 ``LidarClass`` of each point (``UNDEFINED`` where unknown:
                     real WOMD-LiDAR carries no labels).
    sensor_to_world: (4, 4) float64 pose of the sensor in the world frame.
    time_index:      the scenario step the sweep was taken at (normally the current step).
    geometry:        the range image the points come from, when they come from one laser's
                     range image (our simulated sweeps); ``None`` otherwise.
    pixels:          (N, 2) int32 (row, column) of each point in that range image, in the
                     row-major order in which WOMD's tools list a range image's points.
    labelled:        False when ``labels`` are placeholders (a sweep read from real
                     WOMD-LiDAR); such a sweep is not written back, its frames are.
    """
    points: np.ndarray
    labels: np.ndarray
    sensor_to_world: np.ndarray
    time_index: int
    geometry: RangeImageGeometry | None = None
    pixels: np.ndarray | None = None
    labelled: bool = True

    def __post_init__(self) -> None:
        assert self.points.ndim == 2 and self.points.shape[1] == 4, self.points.shape
        assert self.labels.shape == (len(self.points),), self.labels.shape
        assert self.sensor_to_world.shape == (4, 4), self.sensor_to_world.shape
        assert (self.geometry is None) == (self.pixels is None)
        assert self.pixels is None or self.pixels.shape == (len(self.points), 2)

    def points_world(self) -> np.ndarray:
        """(N, 3) float64 point positions in the world frame."""
        xyz = self.points[:, :3].astype(np.float64)  # (N, 3)
        return xyz @ self.sensor_to_world[:3, :3].T + self.sensor_to_world[:3, 3]


def sweep_from_range_image(image: np.ndarray, geometry: RangeImageGeometry,
                           labels: np.ndarray | None, time_index: int) -> LidarSweep:
    """The sweep a range image holds: one point per pixel with a positive range.

    ``image`` is (H, W, C) with channels range, intensity, ... (WOMD's layout); ``labels``
    are per point in row-major pixel order, or ``None`` (all ``UNDEFINED``). The simulator
    and the WOMD-LiDAR reader both build sweeps here, so a sweep and its stored copy agree
    bit for bit."""
    assert image.shape[:2] == (geometry.height, geometry.width), (image.shape, geometry)
    rows, cols = np.nonzero(image[..., 0] > 0)                       # row-major order
    distance = image[rows, cols, 0].astype(np.float64)               # (N,)
    inclination, azimuth = geometry.row_inclinations(), geometry.column_azimuths()
    flat = np.cos(inclination)[rows] * distance                      # (N,) range in x-y
    xyz = np.stack([np.cos(azimuth)[cols] * flat, np.sin(azimuth)[cols] * flat,
                    np.sin(inclination)[rows] * distance], axis=1)   # (N, 3) sensor frame
    points = np.concatenate([xyz, image[rows, cols, 1:2]], axis=1).astype(np.float32)
    if labels is None:
        labels = np.zeros(len(rows), np.uint8)
    return LidarSweep(points=points, labels=np.asarray(labels, np.uint8),
                      sensor_to_world=geometry.sensor_to_world, time_index=time_index,
                      geometry=geometry, pixels=np.stack([rows, cols], 1).astype(np.int32))


@dataclass(eq=False)
class RequiredPrediction:
    """A track the challenge asks to predict: index into ``Tracks`` and its difficulty."""
    track_index: int
    difficulty: int = Difficulty.NONE


@dataclass(eq=False)
class Scenario:
    """One WOMD scene. See the module docstring for the shape letters.

    timestamps_seconds: (L,) float64.
    objects_of_interest: (I,) int32 track **ids** (WOMD's interactive pair).
    compressed_frame_laser_data: WOMD-LiDAR frames (field 12) read from a file, kept as their
        serialized ``CompressedFrameLaserData`` bytes and written back unchanged. Empty for
        scenes whose only LiDAR is ``lidar`` with a ``geometry`` (our simulated sweeps): the
        writer builds their frames from it.
    """
    scenario_id: str
    timestamps_seconds: np.ndarray
    current_time_index: int
    tracks: Tracks
    sdc_track_index: int
    tracks_to_predict: list[RequiredPrediction]
    objects_of_interest: np.ndarray
    map_features: list[MapFeature]
    signals: SignalStates
    lidar: LidarSweep | None = None
    compressed_frame_laser_data: list[bytes] = field(default_factory=list)

    @property
    def num_steps(self) -> int:
        return len(self.timestamps_seconds)

    def features_of(self, kind: type) -> list:
        """All map features of one kind, e.g. ``scenario.features_of(LaneCenter)``."""
        return [f for f in self.map_features if isinstance(f, kind)]

    @property
    def has_lidar(self) -> bool:
        return self.lidar is not None or bool(self.compressed_frame_laser_data)


def _same(a, b) -> bool:
    """Deep, bit-exact equality of containers, arrays (dtype, shape, bytes) and scalars."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(
            _same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return np.float64(a).tobytes() == np.float64(b).tobytes()
    return a == b


def scenarios_equal(a: Scenario, b: Scenario) -> bool:
    """True when two scenarios are identical, floats compared bit for bit."""
    return _same(a, b)
