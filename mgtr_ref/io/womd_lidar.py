"""WOMD-LiDAR: range images in ``Scenario.compressed_frame_laser_data`` (field 12), in NumPy.

WOMD-LiDAR adds to each scene, for every step of the first 1.1 s, one
``CompressedFrameLaserData``: the vehicle ``pose`` of that step, the calibration of each laser,
and each laser's two returns as *range images* (one row per beam, one column per firing
azimuth; channels range, intensity, elongation and no-label-zone). The images are stored
**delta encoded**: quantised to integers, the non-zero integers listed as differences from the
previous one (``residual``), where they are as run lengths of a 1/0 mask (``mask``, starting with
a run of ones), all serialized and ``zlib``-compressed. The top laser's first return also
carries a *pixel pose* image: the vehicle pose (roll, pitch, yaw, x, y, z) at the moment each
pixel fired, which undoes the car's motion during the sweep. The full layout, with field numbers
and the conventions of every step, is in ``book/womd_lidar.md``.

This module does what Waymo's own utilities do (their ``delta_encoder`` and
``womd_lidar_utils``), without TensorFlow:

* ``decompress`` / ``compress``: the delta codec;
* ``frame_points``: every point of one frame, each laser and return, in the vehicle frame of
  that frame, with range, intensity and elongation, in the order Waymo's tools list them;
* ``encode_frames`` / ``sweep_from_frames``: our simulated sweep written as a top-laser range
  image (so Waymo's tools read our files), and read back.

Taught in notebook 01 (``notebooks/01_scenes.ipynb``).

Deviations from the paper: none (the paper uses WOMD-LiDAR as released). Our per-point labels
are not part of WOMD-LiDAR and stay in our own field (``book/deviations.md``, row 1).
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from google.protobuf.message import DecodeError

from mgtr_ref.io.errors import FieldError
from mgtr_ref.io.womd_schema import DeltaEncodedDataProto, FrameLaserDataProto, ScenarioProto
from mgtr_ref.scenario import LidarSweep, RangeImageGeometry, Scenario, sweep_from_range_image


class LaserName(IntEnum):
    """``LaserName.Name`` of ``dataset.proto``."""
    UNKNOWN = 0
    TOP = 1
    FRONT = 2
    SIDE_LEFT = 3
    SIDE_RIGHT = 4
    REAR = 5


RANGE_CHANNELS = ("range", "intensity", "elongation", "no_label_zone")
POSE_CHANNELS = ("roll", "pitch", "yaw", "x", "y", "z")
# Quantisation steps we write with: about 1 mm of range and 1/1000 of our 0-1 intensity;
# for the pixel pose about 1 micro-radian (at 75 m it moves a point by 0.07 mm) and 0.12 mm.
# Powers of two, so the float32 the file stores them in holds them exactly: every reader then
# decodes the values we quantised to, and writing decoded values again changes nothing.
RANGE_IMAGE_PRECISION = (2.0 ** -10, 2.0 ** -10, 2.0 ** -10, 1.0)
POSE_PRECISION = (2.0 ** -20, 2.0 ** -20, 2.0 ** -20, 2.0 ** -13, 2.0 ** -13, 2.0 ** -13)
NOT_IN_NO_LABEL_ZONE = -1.0  # WOMD's value of the fourth channel for an ordinary return
# What one range image may declare, with room above WOMD-LiDAR's largest (the top laser:
# 64 beams x 2,650 firings, 4 channels; its pixel poses 6) and our simulated sweeps (32 x 1,024):
# a crafted record cannot make a reader allocate more than about 70 MB for one image.
MAX_BEAMS, MAX_FIRINGS, MAX_CHANNELS = 256, 4096, 8
MAX_VALUES = MAX_BEAMS * MAX_FIRINGS * MAX_CHANNELS
# A serialized DeltaEncodedData holds at most one residual varint (<= 10 bytes) and one mask
# run (<= 10 bytes) per value, with their field tags, and its metadata: what zlib may inflate.
MAX_INFLATED = 22 * MAX_VALUES + 4096


# ----------------------------------------------------------------------------- delta codec
def decompress(blob: bytes, where: str = "range image") -> np.ndarray:
    """(H, W, C) float64 range image from ``zlib(DeltaEncodedData)`` bytes.

    Raises ``FieldError`` naming ``where`` for bytes that are not a delta-encoded image, or
    that declare or inflate to more than a range image holds (``MAX_BEAMS`` x
    ``MAX_FIRINGS`` x ``MAX_CHANNELS``), before any large allocation."""
    try:
        message = DeltaEncodedDataProto.FromString(_inflate(blob, where))
    except (zlib.error, DecodeError) as error:
        raise FieldError(where, f"not a zlib-compressed DeltaEncodedData ({error})") from None
    shape = tuple(int(d) for d in message.metadata.shape)
    if len(shape) != 3 or min(shape) < 1:
        raise FieldError(where, f"metadata.shape is {list(shape)}, expected [H, W, C]")
    if shape[0] > MAX_BEAMS or shape[1] > MAX_FIRINGS or shape[2] > MAX_CHANNELS:
        raise FieldError(where, f"metadata.shape is {list(shape)}, larger than a range image "
                                f"holds ({MAX_BEAMS} beams, {MAX_FIRINGS} firings, "
                                f"{MAX_CHANNELS} channels at most)")
    precision = np.array(message.metadata.quant_precision, np.float32).astype(np.float64)
    if len(precision) != shape[2]:
        raise FieldError(where, f"{len(precision)} quant_precision values for "
                                f"{shape[2]} channels")
    runs = np.array(message.mask, np.int64)                          # alternating 1/0 runs
    size = shape[0] * shape[1] * shape[2]
    if runs.sum() != size:
        raise FieldError(where, f"the mask covers {int(runs.sum())} values, the shape "
                                f"{list(shape)} has {size}")
    nonzero = np.repeat(np.arange(len(runs)) % 2 == 0, runs)        # (C*H*W,) bool
    residual = np.array(message.residual, np.int64)
    if residual.size != int(nonzero.sum()):
        raise FieldError(where, f"{residual.size} residuals for {int(nonzero.sum())} "
                                "non-zero mask entries")
    flat = np.zeros(size, np.int64)
    flat[nonzero] = np.cumsum(residual)
    image = flat.reshape(shape[2], shape[0], shape[1]).transpose(1, 2, 0)   # (H, W, C)
    return image.astype(np.float64) * precision


def _inflate(blob: bytes, where: str) -> bytes:
    """``zlib.decompress(blob)``, stopped at ``MAX_INFLATED`` bytes (a zlib bomb is refused
    with ``FieldError`` instead of filling the memory)."""
    inflater = zlib.decompressobj()
    data = inflater.decompress(blob, MAX_INFLATED)
    if inflater.unconsumed_tail:
        raise FieldError(where, f"inflates to more than {MAX_INFLATED:,} bytes, more than a "
                                "range image holds")
    if not inflater.eof:
        raise zlib.error("incomplete or truncated stream")
    return data


def compress(image: np.ndarray, precision) -> bytes:
    """``zlib(DeltaEncodedData)`` bytes of an (H, W, C) image quantised to ``precision``
    (one step per channel, or one for all); values round half to even, as NumPy rounds."""
    image = np.asarray(image, np.float64)
    assert image.ndim == 3, image.shape
    steps = np.broadcast_to(np.asarray(precision, np.float64), (image.shape[2],))
    if np.any(steps <= 0):
        raise ValueError(f"quantisation steps must be positive, got {steps.tolist()}")
    quantised = np.round(image / steps).astype(np.int64)     # the file stores float32 steps
    flat = quantised.transpose(2, 0, 1).reshape(-1)                       # (C*H*W,)
    nonzero = flat != 0
    values = flat[nonzero]
    residual = np.diff(values, prepend=0) if values.size else values
    change = np.flatnonzero(nonzero[1:] != nonzero[:-1]) + 1
    runs = np.diff(np.concatenate([[0], change, [flat.size]]))
    if not nonzero[0]:
        runs = np.concatenate([[0], runs])                               # runs start with ones
    message = DeltaEncodedDataProto(residual=residual.tolist(), mask=runs.tolist())
    message.metadata.shape.extend(list(image.shape))
    message.metadata.quant_precision.extend(steps.astype(np.float32).tolist())
    return zlib.compress(message.SerializeToString())


# ------------------------------------------------------------------------------ geometry
def pose_matrices(pose: np.ndarray) -> np.ndarray:
    """(..., 4, 4) transforms from (..., 6) roll, pitch, yaw, x, y, z.

    The rotation is ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``: roll about x first, then pitch, then
    yaw, as WOMD defines it."""
    roll, pitch, yaw = (pose[..., i] for i in range(3))
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    out = np.zeros(pose.shape[:-1] + (4, 4))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = cy * cp, cy * sp * sr - sy * cr, \
        cy * sp * cr + sy * sr
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = sy * cp, sy * sp * sr + cy * cr, \
        sy * sp * cr - cy * sr
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 2] = -sp, cp * sr, cp * cr
    out[..., :3, 3] = pose[..., 3:6]
    out[..., 3, 3] = 1.0
    return out


def pose_values(matrix: np.ndarray) -> np.ndarray:
    """(6,) roll, pitch, yaw, x, y, z of a 4x4 transform (inverse of ``pose_matrices``)."""
    r = matrix[:3, :3]
    return np.array([np.arctan2(r[2, 1], r[2, 2]), -np.arcsin(np.clip(r[2, 0], -1, 1)),
                     np.arctan2(r[1, 0], r[0, 0]), *matrix[:3, 3]])


def quantised_pose(matrix: np.ndarray) -> np.ndarray:
    """The 4x4 transform nearest ``matrix`` that a pixel-pose image stores exactly.

    A sweep whose frame pose is quantised like this gets back, through Waymo's top-laser
    path (frame pose^-1 @ pixel pose), exactly its own points."""
    steps = np.asarray(POSE_PRECISION)
    return pose_matrices(np.round(pose_values(matrix) / steps) * steps)


def inclinations_from_range(low: float, high: float, height: int) -> np.ndarray:
    """(H,) evenly spread beam inclinations, ascending, for a calibration with only
    ``beam_inclination_min`` and ``_max`` (pixel centres: half a row in from each end)."""
    return (0.5 + np.arange(height)) / height * (high - low) + low


@dataclass(eq=False)
class FramePoints:
    """Every point of one WOMD-LiDAR frame, in the order Waymo's utilities list them: laser
    by laser as stored, first return then second, row-major over each range image.

    xyz:        (N, 3) float64 metres, vehicle frame of this frame.
    range:      (N,) float64 metres; intensity, elongation: (N,) float64 as stored.
    laser:      (N,) int8 ``LaserName``; return_index: (N,) int8, 1 or 2.
    pixel:      (N, 2) int32 (row, column) in the range image.
    pose:       (4, 4) float64 vehicle -> world of this frame.
    """
    xyz: np.ndarray
    range: np.ndarray
    intensity: np.ndarray
    elongation: np.ndarray
    laser: np.ndarray
    return_index: np.ndarray
    pixel: np.ndarray
    pose: np.ndarray

    def xyz_world(self) -> np.ndarray:
        """(N, 3) float64 points in the world frame."""
        return self.xyz @ self.pose[:3, :3].T + self.pose[:3, 3]

    def select(self, keep: np.ndarray) -> FramePoints:
        """The points where ``keep`` (an (N,) bool mask) is true."""
        return FramePoints(*(getattr(self, name)[keep] for name in (
            "xyz", "range", "intensity", "elongation", "laser", "return_index", "pixel")),
            pose=self.pose)


def parse_frame(blob: bytes, where: str):
    """A ``CompressedFrameLaserData`` message from its bytes, or ``FieldError``."""
    try:
        return FrameLaserDataProto.FromString(blob)
    except DecodeError as error:
        raise FieldError(where, f"not a CompressedFrameLaserData message ({error})") from None


def frame_pose(frame, where: str) -> np.ndarray:
    """(4, 4) vehicle -> world pose of a parsed frame."""
    values = np.array(frame.pose.transform, np.float64)
    if values.size != 16:
        raise FieldError(f"{where}.pose", f"{values.size} values, expected 16 (a 4x4 matrix)")
    return values.reshape(4, 4)


def _geometry(calibration, height: int, width: int, pose: np.ndarray, where: str):
    if len(calibration.beam_inclinations):
        inclinations = np.array(calibration.beam_inclinations, np.float64)
    else:
        inclinations = inclinations_from_range(calibration.beam_inclination_min,
                                               calibration.beam_inclination_max, height)
    if len(inclinations) != height:
        raise FieldError(f"{where}.beam_inclinations", f"{len(inclinations)} inclinations for "
                                                        f"a range image of {height} rows")
    extrinsic = np.array(calibration.extrinsic.transform, np.float64)
    if extrinsic.size != 16:
        raise FieldError(f"{where}.extrinsic", f"{extrinsic.size} values, expected 16")
    return RangeImageGeometry(inclinations, width, extrinsic.reshape(4, 4), pose)


def _calibrations(frame, where: str) -> dict:
    return {int(c.name): c for c in frame.laser_calibrations}


def laser_range_image(frame, laser_index: int, return_index: int, where: str,
                      pixel_poses: bool = True):
    """(image, geometry, pixel pose image or None) of one return of one laser of a frame
    (the pixel poses are those of a top laser, unless ``pixel_poses`` is False)."""
    laser = frame.lasers[laser_index]
    name = _laser_name(laser.name)
    at = f"{where}.lasers[{laser_index}] ({name})"
    compressed = laser.ri_return1 if return_index == 1 else laser.ri_return2
    image = decompress(compressed.range_image_delta_compressed,
                       f"{at}.ri_return{return_index}.range_image_delta_compressed")
    calibration = _calibrations(frame, where).get(int(laser.name))
    if calibration is None:
        raise FieldError(f"{where}.laser_calibrations", f"no calibration for laser {name}")
    geometry = _geometry(calibration, image.shape[0], image.shape[1], frame_pose(frame, where),
                         f"{where}.laser_calibrations[{name}]")
    pixel_pose = None
    if pixel_poses and laser.name == LaserName.TOP:   # only the top laser has them
        pixel_pose = decompress(laser.ri_return1.range_image_pose_delta_compressed,
                                f"{at}.ri_return1.range_image_pose_delta_compressed")
        if pixel_pose.shape != image.shape[:2] + (6,):
            raise FieldError(f"{at}.ri_return1.range_image_pose_delta_compressed",
                             f"pixel poses of shape {list(pixel_pose.shape)} for a range image "
                             f"of shape {list(image.shape)}")
    return image, geometry, pixel_pose


def _laser_name(value: int) -> str:
    return LaserName(value).name if value in LaserName._value2member_map_ else str(value)


def range_image_points(image: np.ndarray, geometry: RangeImageGeometry,
                       pixel_pose: np.ndarray | None):
    """(xyz (N, 3) vehicle frame, pixels (N, 2)) of a range image's positive-range pixels.

    With a pixel pose (the top laser), each point goes sensor -> vehicle at its firing time
    -> world -> vehicle at the frame's time; without, sensor -> vehicle."""
    rows, cols = np.nonzero(image[..., 0] > 0)
    sensor = geometry.directions()[rows, cols] * image[rows, cols, 0:1]      # (N, 3)
    extrinsic = geometry.extrinsic
    xyz = sensor @ extrinsic[:3, :3].T + extrinsic[:3, 3]                    # vehicle frame
    if pixel_pose is not None:
        poses = pose_matrices(pixel_pose[rows, cols])                       # (N, 4, 4)
        world = np.einsum("nij,nj->ni", poses[:, :3, :3], xyz) + poses[:, :3, 3]
        to_vehicle = np.linalg.inv(geometry.frame_pose)
        xyz = world @ to_vehicle[:3, :3].T + to_vehicle[:3, 3]
    return xyz, np.stack([rows, cols], 1).astype(np.int32)


def frame_points(blob: bytes, where: str = "compressed_frame_laser_data") -> FramePoints:
    """Every point of one frame (see ``FramePoints``); ``where`` prefixes error fields."""
    frame = parse_frame(blob, where)
    pose = frame_pose(frame, where)
    parts = []
    for i, laser in enumerate(frame.lasers):
        for return_index in (1, 2):
            image, geometry, pixel_pose = laser_range_image(frame, i, return_index, where)
            xyz, pixel = range_image_points(image, geometry, pixel_pose)
            channels = image[pixel[:, 0], pixel[:, 1]]
            count = len(xyz)
            parts.append((xyz, channels[:, 0], channels[:, 1], channels[:, 2],
                          np.full(count, laser.name, np.int8),
                          np.full(count, return_index, np.int8), pixel))
    if not parts:
        empty = (np.zeros((0, 3)), *(np.zeros(0),) * 3, np.zeros(0, np.int8),
                 np.zeros(0, np.int8), np.zeros((0, 2), np.int32))
        return FramePoints(*empty, pose=pose)
    return FramePoints(*(np.concatenate(column) for column in zip(*parts, strict=True)),
                       pose=pose)


def frame_summary(blobs: list[bytes], where: str = "compressed_frame_laser_data") -> list:
    """[(laser names, number of calibrations)] per frame, without decoding any image."""
    out = []
    for f, blob in enumerate(blobs):
        frame = parse_frame(blob, f"{where}[{f}]")
        out.append(([_laser_name(laser.name) for laser in frame.lasers],
                    len(frame.laser_calibrations)))
    return out


# ------------------------------------------------------------------- our sweeps in field 12
def sweep_range_image(sweep: LidarSweep) -> np.ndarray:
    """(H, W, 4) range image of a sweep that has a ``geometry`` (no return: all zeros)."""
    geometry = sweep.geometry
    image = np.zeros((geometry.height, geometry.width, 4))
    rows, cols = sweep.pixels[:, 0], sweep.pixels[:, 1]
    image[rows, cols, 0] = np.linalg.norm(sweep.points[:, :3].astype(np.float64), axis=1)
    image[rows, cols, 1] = sweep.points[:, 3]
    image[rows, cols, 3] = NOT_IN_NO_LABEL_ZONE
    return image


def quantised_range_image(image: np.ndarray) -> np.ndarray:
    """``image`` as a reader decodes it after ``compress`` with ``RANGE_IMAGE_PRECISION``
    (pixels whose range rounds to 0 become empty)."""
    steps = np.asarray(RANGE_IMAGE_PRECISION)
    out = np.round(image / steps) * steps
    out[out[..., 0] <= 0] = 0.0
    return out


def _step_pose(scenario: Scenario, t: int, at_sweep: np.ndarray) -> np.ndarray:
    """Vehicle -> world at step ``t``: the self-driving car's position and heading (its height
    taken from the sweep's frame pose), or the sweep's pose where the car is not valid."""
    tracks, sdc = scenario.tracks, scenario.sdc_track_index
    if not tracks.valid[sdc, t]:
        return at_sweep
    x, y, heading = tracks.states[sdc, t, [0, 1, 6]]
    c, s = np.cos(heading), np.sin(heading)
    pose = np.eye(4)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:3, 3] = x, y, at_sweep[2, 3]
    return pose


def encode_frames(scenario: Scenario, past: dict[int, LidarSweep] | None = None) -> list[bytes]:
    """Field 12 of a scene whose sweep has a ``geometry``: one frame per step up to the
    sweep's, each with its vehicle pose and the top laser's calibration; the sweep's step holds
    the top laser's two returns (the second empty) and the pixel-pose image, and so does every
    step with a sweep in ``past`` (step -> sweep with a geometry: the simulator's sweeps of
    the earlier steps, when it makes them)."""
    sweep = scenario.lidar
    sweeps = {**(past or {}), sweep.time_index: sweep}
    blobs = []
    for t in range(sweep.time_index + 1):
        frame = FrameLaserDataProto()
        at = sweeps.get(t)
        geometry = (at or sweep).geometry
        pose = at.geometry.frame_pose if at is not None else _step_pose(
            scenario, t, sweep.geometry.frame_pose)
        frame.pose.transform.extend(pose.reshape(-1).tolist())
        calibration = frame.laser_calibrations.add(name=LaserName.TOP)
        calibration.beam_inclinations.extend(geometry.beam_inclinations.tolist())
        spacing = np.diff(geometry.beam_inclinations).mean() if geometry.height > 1 else 0.0
        calibration.beam_inclination_min = float(geometry.beam_inclinations[0] - spacing / 2)
        calibration.beam_inclination_max = float(geometry.beam_inclinations[-1] + spacing / 2)
        calibration.extrinsic.transform.extend(geometry.extrinsic.reshape(-1).tolist())
        if at is not None:
            _add_top_laser(frame, at)
        blobs.append(frame.SerializeToString())
    return blobs


def _add_top_laser(frame, sweep: LidarSweep) -> None:
    """The TOP laser of one of our sweeps: its range image, an empty second return, and the
    pixel poses (the sweep is instantaneous: every pixel has the frame's pose)."""
    geometry = sweep.geometry
    image = sweep_range_image(sweep)
    pixel_pose = np.broadcast_to(pose_values(geometry.frame_pose),
                                 (geometry.height, geometry.width, 6))
    laser = frame.lasers.add(name=LaserName.TOP)
    laser.ri_return1.range_image_delta_compressed = compress(image, RANGE_IMAGE_PRECISION)
    laser.ri_return1.range_image_pose_delta_compressed = compress(pixel_pose, POSE_PRECISION)
    laser.ri_return2.range_image_delta_compressed = compress(np.zeros_like(image),
                                                             RANGE_IMAGE_PRECISION)


def frames_hold_only(blobs: list[bytes], time_index: int) -> bool:
    """True when no frame but ``time_index``'s holds a laser (``encode_frames`` without
    ``past`` then rebuilds them from the sweep alone)."""
    return all(t == time_index or not len(parse_frame(blob, f"frame {t}").lasers)
               for t, blob in enumerate(blobs))


def sweep_from_frames(blobs: list[bytes], labels: np.ndarray | None, time_index: int,
                      laser_name: int = LaserName.TOP,
                      where: str = "compressed_frame_laser_data") -> LidarSweep:
    """Our sweep from field 12: the first return of ``laser_name`` at step ``time_index``,
    its points in the sensor frame, labelled point for point by ``labels``."""
    if not 0 <= time_index < len(blobs):
        raise FieldError(where, f"no frame for step {time_index} ({len(blobs)} frames)")
    at = f"{where}[{time_index}]"
    frame = parse_frame(blobs[time_index], at)
    found = [i for i, laser in enumerate(frame.lasers) if laser.name == laser_name]
    if not found:
        raise FieldError(f"{at}.lasers", f"no {_laser_name(laser_name)} laser")
    image, geometry, _ = laser_range_image(frame, found[0], 1, at, pixel_poses=False)
    count = int((image[..., 0] > 0).sum())
    if labels is not None and len(labels) != count:
        raise FieldError(f"{at}.lasers[{found[0]}].ri_return1",
                         f"{count} points, but {len(labels)} labels in mgtr_lidar_sweep")
    return sweep_from_range_image(image, geometry, labels, time_index)


def sweep_of_real_frame(blobs: list[bytes], time_index: int,
                        where: str = "compressed_frame_laser_data") -> LidarSweep:
    """A sweep from real WOMD-LiDAR: the first returns of every laser at step ``time_index``
    (the last frame if there are fewer), unlabelled (``UNDEFINED``, ``labelled=False``).

    The points are put in the top laser's frame (the vehicle frame if there is no top laser),
    as our simulated sweeps are: the LiDAR extractor works around the sensor."""
    t = min(time_index, len(blobs) - 1)
    at = f"{where}[{t}]"
    points = frame_points(blobs[t], at)
    first = points.select(points.return_index == 1)
    to_world = first.pose
    top = [c for c in parse_frame(blobs[t], at).laser_calibrations if c.name == LaserName.TOP]
    xyz = first.xyz
    if top:
        extrinsic = np.array(top[0].extrinsic.transform, np.float64).reshape(4, 4)
        to_sensor = np.linalg.inv(extrinsic)
        xyz = xyz @ to_sensor[:3, :3].T + to_sensor[:3, 3]
        to_world = first.pose @ extrinsic
    xyzi = np.concatenate([xyz, first.intensity[:, None]], 1).astype(np.float32)
    return LidarSweep(points=xyzi, labels=np.zeros(len(xyzi), np.uint8),
                      sensor_to_world=to_world, time_index=t, labelled=False)


# ---------------------------------------------------------- motion and LiDAR files, by record
def split_record(data: bytes) -> tuple[bytes, bytes]:
    """(motion, lidar) records of one ``Scenario`` record, as WOMD-LiDAR is distributed: the
    LiDAR record holds only ``scenario_id``, field 12 and our labels; the motion record all the
    rest. ``merge_records`` puts them back together."""
    scene = ScenarioProto.FromString(data)
    lidar = ScenarioProto(scenario_id=scene.scenario_id)
    lidar.compressed_frame_laser_data.extend(scene.compressed_frame_laser_data)
    if scene.HasField("mgtr_lidar_sweep"):
        lidar.mgtr_lidar_sweep.CopyFrom(scene.mgtr_lidar_sweep)
    scene.ClearField("compressed_frame_laser_data")
    scene.ClearField("mgtr_lidar_sweep")
    return scene.SerializeToString(), lidar.SerializeToString()


def merge_records(motion: bytes, lidar: bytes, where: str = "record") -> bytes:
    """A motion record with the LiDAR record of the same scene added, as Waymo's
    ``augment_womd_scenario_with_lidar_points`` does (field 12 appended), plus our labels
    (field 1000) when the LiDAR record has them. Raises ``FieldError`` when the scenario ids
    differ or the motion record already holds LiDAR."""
    scene, extra = ScenarioProto.FromString(motion), ScenarioProto.FromString(lidar)
    if scene.scenario_id != extra.scenario_id:
        raise FieldError(f"{where}.scenario_id", f"motion scenario {scene.scenario_id!r} and "
                                                 f"LiDAR scenario {extra.scenario_id!r} differ")
    if not len(extra.compressed_frame_laser_data):
        raise FieldError(f"{where}.compressed_frame_laser_data",
                         f"the LiDAR record of scenario {extra.scenario_id} holds no frames "
                         "(is it a motion record?)")
    if len(scene.compressed_frame_laser_data) or scene.HasField("mgtr_lidar_sweep"):
        raise FieldError(f"{where}.compressed_frame_laser_data",
                         f"scenario {scene.scenario_id} already holds LiDAR data")
    scene.compressed_frame_laser_data.extend(extra.compressed_frame_laser_data)
    if extra.HasField("mgtr_lidar_sweep"):
        scene.mgtr_lidar_sweep.CopyFrom(extra.mgtr_lidar_sweep)
    return scene.SerializeToString()


def lasers_per_frame(scenario: Scenario) -> list[list[str]]:
    """The laser names of each field-12 frame the scene has in a file (or would have once
    written: a sweep with a geometry becomes frames 0..its step, the last one TOP)."""
    if scenario.compressed_frame_laser_data:
        return [names for names, _ in frame_summary(scenario.compressed_frame_laser_data)]
    sweep = scenario.lidar
    if sweep is None or sweep.geometry is None:
        return []
    return [[] for _ in range(sweep.time_index)] + [[LaserName.TOP.name]]
