"""WOMD-LiDAR files: merge LiDAR records into motion records, split them apart, export points.

WOMD-LiDAR is distributed apart from the motion data: files of ``Scenario`` records that hold
only a ``scenario_id`` and field 12, to be merged into the motion scenario of the same id
(Waymo's ``augment_womd_scenario_with_lidar_points``). ``merge_lidar_files`` does that for
whole files, ``split_lidar_files`` is its inverse (for our simulated scenes, whose LiDAR
records also carry our labels), and ``export_points`` writes the decoded points of one frame
of one scenario to an ``.npz`` file for other tools.

Errors name the file and record; nothing is written unless every input is consistent, and
every output file appears whole or not at all (``TFRecordWriter``).

Taught in notebook 01 (``notebooks/01_scenes.ipynb``).

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mgtr_ref.io.errors import FieldError
from mgtr_ref.io.tfrecord import RecordError, TFRecordWriter, iter_records, read_record_at
from mgtr_ref.io.womd_lidar import frame_points, merge_records, parse_frame, split_record
from mgtr_ref.io.womd_scenario import _decode_lidar
from mgtr_ref.io.womd_schema import ScenarioProto

# Names of the arrays ``export_points`` writes (documented in its docstring).
EXPORT_ARRAYS = ("x", "y", "z", "range", "intensity", "elongation", "laser", "return_index",
                 "row", "col", "label", "pose", "scenario_id", "frame")


def _parse(path: Path, record) -> ScenarioProto:
    try:
        return ScenarioProto.FromString(record.data)
    except Exception as error:  # noqa: BLE001 (protobuf's DecodeError and friends)
        raise RecordError(path, record.index, record.offset,
                          f"not a WOMD Scenario proto ({error})") from None


@dataclass
class MergeReport:
    """What ``merge_lidar_files`` did."""
    merged: int = 0                                          # scenarios given their LiDAR
    without_lidar: list[str] = field(default_factory=list)   # kept as they were (allowed)
    unused_lidar: list[str] = field(default_factory=list)    # LiDAR ids with no motion scene
    files: list[Path] = field(default_factory=list)          # the files written


def _missing(what: str, ids: list[str], flag: str) -> ValueError:
    shown = ", ".join(ids[:5]) + (f" and {len(ids) - 5} more" if len(ids) > 5 else "")
    return ValueError(f"{len(ids)} {what}: {shown} (pass {flag} to go on without them)")


def _motion_id(path: Path, record) -> str:
    scene = _parse(path, record)
    if len(scene.compressed_frame_laser_data) or scene.HasField("mgtr_lidar_sweep"):
        raise RecordError(path, record.index, record.offset, f"scenario {scene.scenario_id} "
                          "holds LiDAR already (a merged file, or not a motion file?)")
    return scene.scenario_id


def merge_lidar_files(motion: list[Path], lidar: list[Path], out_dir: str | os.PathLike,
                      allow_missing: bool = False) -> MergeReport:
    """Write each motion file to ``out_dir`` (same name) with every scenario's LiDAR added.

    First every LiDAR record is indexed by scenario id (a ``ValueError`` names an id found
    twice) and every motion id is read; unless ``allow_missing``, a motion scenario without
    LiDAR, or LiDAR without a motion scenario, is an error listing them, before anything is
    written."""
    where: dict[str, tuple[Path, int, int]] = {}
    for path in lidar:
        for record in iter_records(path):
            scene = _parse(path, record)
            scenario_id = scene.scenario_id
            if not len(scene.compressed_frame_laser_data):
                raise RecordError(path, record.index, record.offset, f"scenario {scenario_id}: "
                                  "no compressed_frame_laser_data (not a LiDAR record)")
            if scenario_id in where:
                first = where[scenario_id]
                raise ValueError(f"{path}: record {record.index}: scenario {scenario_id} has "
                                 f"LiDAR in {first[0]} (record {first[1]}) already")
            where[scenario_id] = (path, record.index, record.offset)
    motion_ids = [[_motion_id(path, r) for r in iter_records(path)] for path in motion]
    names = [path.name for path in motion]
    if len(set(names)) != len(names):
        raise ValueError("--motion: two files share a name; their outputs would collide")
    first_of: dict[str, Path] = {}
    for path, ids in zip(motion, motion_ids, strict=True):
        for scenario_id in ids:
            if scenario_id in first_of:
                raise ValueError(f"{path}: scenario {scenario_id} is in {first_of[scenario_id]}"
                                 " already (each motion scenario must be given once)")
            first_of[scenario_id] = path
    seen = set(first_of)
    report = MergeReport(without_lidar=[i for ids in motion_ids for i in ids if i not in where],
                         unused_lidar=sorted(set(where) - seen))
    if not allow_missing and report.without_lidar:
        raise _missing("motion scenario(s) have no LiDAR record", report.without_lidar,
                       "--allow-missing")
    if not allow_missing and report.unused_lidar:
        raise _missing("LiDAR record(s) match no motion scenario", report.unused_lidar,
                       "--allow-missing")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for path in motion:
        target = out / path.name
        with TFRecordWriter(target) as writer:
            for record in iter_records(path):
                scenario_id = _parse(path, record).scenario_id
                if scenario_id not in where:
                    writer.write(record.data)
                    continue
                lidar_path, index, offset = where[scenario_id]
                try:
                    merged = merge_records(record.data, read_record_at(lidar_path, index, offset))
                except FieldError as error:
                    raise RecordError(path, record.index, record.offset, str(error)) from None
                _check_labels(merged, lidar_path, index, offset)
                writer.write(merged)
                report.merged += 1
        report.files.append(target)
    return report


def _check_labels(merged: bytes, lidar_path: Path, index: int, offset: int) -> None:
    """A merged scene whose LiDAR record carries our labels must read back: as many labels as
    its sweep has points (else every reader would refuse the output); ``RecordError`` naming
    the LiDAR file and record. Real WOMD-LiDAR records carry none and are not decoded here."""
    scene = ScenarioProto.FromString(merged)
    if not scene.HasField("mgtr_lidar_sweep"):
        return
    try:
        _decode_lidar(scene)
    except FieldError as error:
        raise RecordError(lidar_path, index, offset, str(error)) from None


def split_lidar_files(files: list[Path], out_dir: str | os.PathLike) -> int:
    """Write ``out_dir/motion/NAME`` and ``out_dir/lidar/NAME`` for each file: the scenes
    without their LiDAR, and the LiDAR records alone (WOMD-LiDAR's layout). Returns the
    number of scenarios split."""
    names = [path.name for path in files]
    if len(set(names)) != len(names):
        shared = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"two input files share the name {shared[0]}: their outputs "
                         "(motion/NAME, lidar/NAME) would overwrite each other; rename one")
    out = Path(out_dir)
    count = 0
    for path in files:
        with TFRecordWriter(out / "motion" / path.name) as motion, \
                TFRecordWriter(out / "lidar" / path.name) as lidar:
            for record in iter_records(path):
                _parse(path, record)
                scene, frames = split_record(record.data)
                motion.write(scene)
                lidar.write(frames)
                count += 1
    return count


def _default_frame(scene: ScenarioProto, path: Path) -> int:
    with_lasers = [f for f, blob in enumerate(scene.compressed_frame_laser_data)
                   if len(parse_frame(blob, f"compressed_frame_laser_data[{f}]").lasers)]
    if not with_lasers:
        raise ValueError(f"{path}: scenario {scene.scenario_id}: no frame of "
                         "compressed_frame_laser_data holds a laser")
    current = scene.current_time_index
    return current if current in with_lasers else with_lasers[-1]


def export_points(path: str | os.PathLike, out: str | os.PathLike,
                  scenario_id: str | None = None, frame: int | None = None) -> dict:
    """Write the decoded points of one frame of one scenario to ``out`` (``.npz``).

    The frame defaults to the current step's (or the last one holding a laser). Arrays, one
    entry per point in the order of Waymo's utilities (laser by laser, first return then
    second, row-major over each range image), unless said otherwise:

    * ``x``, ``y``, ``z``: float32 metres, vehicle frame of that frame;
    * ``range``, ``intensity``, ``elongation``: float32, as stored;
    * ``laser``: int8 ``LaserName`` (1 TOP, 2 FRONT, 3 SIDE_LEFT, 4 SIDE_RIGHT, 5 REAR);
    * ``return_index``: int8, 1 or 2; ``row``, ``col``: int32 pixel of the range image;
    * ``label``: uint8 ``LidarClass`` from our labels (0, UNDEFINED, where there are none);
    * ``pose``: (4, 4) float64 vehicle -> world of the frame; ``scenario_id``: str;
      ``frame``: int, the frame (= step) index.

    Returns the arrays written."""
    path = Path(path)
    for record in iter_records(path):
        scene = _parse(path, record)
        if scenario_id is None or scene.scenario_id == scenario_id:
            break
    else:
        raise KeyError(f"{path}: no scenario with id {scenario_id!r}" if scenario_id
                       else f"{path}: the file holds no scenario")
    frames = list(scene.compressed_frame_laser_data)
    if not frames:
        legacy = scene.HasField("mgtr_lidar_sweep")
        raise ValueError(f"{path}: scenario {scene.scenario_id} has no WOMD-LiDAR frames "
                         "(field 12)" + ("; its sweep is in the layout of older mgtr_ref "
                                         "files: read and write it again to convert it"
                                         if legacy else ""))
    if frame is None:
        frame = _default_frame(scene, path)
    if not 0 <= frame < len(frames):
        raise ValueError(f"--frame {frame}: scenario {scene.scenario_id} has frames 0 to "
                         f"{len(frames) - 1}")
    try:
        points = frame_points(frames[frame], f"compressed_frame_laser_data[{frame}]")
    except FieldError as error:
        raise RecordError(path, record.index, record.offset, str(error)) from None
    label = np.zeros(len(points.xyz), np.uint8)
    sweep = scene.mgtr_lidar_sweep
    if scene.HasField("mgtr_lidar_sweep") and sweep.HasField("range_image_laser") \
            and sweep.time_index == frame:
        ours = (points.laser == sweep.range_image_laser) & (points.return_index == 1)
        labels = np.frombuffer(sweep.labels, np.uint8)
        if len(labels) != ours.sum():
            raise RecordError(path, record.index, record.offset,
                              f"field 'mgtr_lidar_sweep.labels': {len(labels)} labels for "
                              f"{int(ours.sum())} points of frame {frame}")
        label[ours] = labels
    arrays = {"x": points.xyz[:, 0].astype(np.float32), "y": points.xyz[:, 1].astype(np.float32),
              "z": points.xyz[:, 2].astype(np.float32),
              "range": points.range.astype(np.float32),
              "intensity": points.intensity.astype(np.float32),
              "elongation": points.elongation.astype(np.float32),
              "laser": points.laser, "return_index": points.return_index,
              "row": points.pixel[:, 0], "col": points.pixel[:, 1], "label": label,
              "pose": points.pose, "scenario_id": np.array(scene.scenario_id),
              "frame": np.array(frame)}
    assert tuple(arrays) == EXPORT_ARRAYS
    out = Path(out)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent)
    try:
        with os.fdopen(fd, "wb") as stream:   # np.savez would add ".npz" to a bare name
            np.savez(stream, **arrays)
        os.replace(tmp, out)                  # a file already at ``out`` survives a failure
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return arrays
