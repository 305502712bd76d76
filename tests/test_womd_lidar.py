"""WOMD-LiDAR in NumPy against Waymo's official utilities (fixtures from
``tests/fixtures/womd_lidar/make_fixtures.py``), and our sweeps in field 12."""
from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
import pytest

from mgtr_ref.io import FieldError, read_scenarios, write_scenarios
from mgtr_ref.io.tfrecord import iter_records
from mgtr_ref.io.womd_lidar import (LaserName, compress, decompress, frame_points, merge_records,
                                    parse_frame, pose_matrices, pose_values, split_record,
                                    sweep_from_frames)
from mgtr_ref.io.womd_scenario import decode_scenario, encode_scenario
from mgtr_ref.io.womd_schema import ScenarioProto
from mgtr_ref.scenario import scenarios_equal

FIXTURES = Path(__file__).parent / "fixtures" / "womd_lidar"
CASES = dict(np.load(FIXTURES / "cases.npz"))
CODEC = sorted({k.split("/")[1] for k in CASES if k.startswith("codec/")})


@pytest.mark.parametrize("case", CODEC)
def test_decompress_equals_official(case):
    blob = CASES[f"codec/{case}/blob"].tobytes()
    np.testing.assert_array_equal(decompress(blob), CASES[f"codec/{case}/decoded"])


@pytest.mark.parametrize("case", CODEC)
def test_compress_writes_what_official_compress_writes(case):
    precision = CASES[f"codec/{case}/precision"]
    ours = compress(CASES[f"codec/{case}/image"], precision if len(precision) > 1 else precision[0])
    assert zlib.decompress(ours) == zlib.decompress(CASES[f"codec/{case}/blob"].tobytes())


@pytest.mark.parametrize("laser, name", [(0, "top"), (1, "front")])
def test_frame_points_equal_official_extraction(laser, name):
    points = frame_points(CASES["frame/blob"].tobytes())
    for return_index in (1, 2):
        which = [LaserName.TOP, LaserName.FRONT][laser]
        mine = points.select((points.laser == which) & (points.return_index == return_index))
        xyz = CASES[f"frame/{name}/xyz{return_index}"]
        features = CASES[f"frame/{name}/features{return_index}"]
        assert len(mine.xyz) == len(xyz) > 0
        np.testing.assert_allclose(mine.xyz, xyz, atol=1e-4, rtol=0)
        np.testing.assert_allclose(np.c_[mine.range, mine.intensity, mine.elongation], features,
                                   atol=1e-6, rtol=0)


def test_top_laser_pixel_poses_matter():
    """The fixture's car moves 1.5 m and turns during the sweep: ignoring the pixel poses
    would misplace the points by up to that much, so the comparison above checks them."""
    frame = parse_frame(CASES["frame/blob"].tobytes(), "frame")
    from mgtr_ref.io.womd_lidar import laser_range_image, range_image_points
    image, geometry, pixel_pose = laser_range_image(frame, 0, 1, "frame")
    with_poses, _ = range_image_points(image, geometry, pixel_pose)
    without, _ = range_image_points(image, geometry, None)
    assert np.abs(with_poses - without).max() > 0.5


def test_pose_values_invert_pose_matrices():
    pose = np.array([0.03, -0.2, 2.9, 10.0, -4.0, 1.5])
    np.testing.assert_allclose(pose_values(pose_matrices(pose)), pose, atol=1e-12)


def test_official_tools_read_our_town_sweep():
    """Our simulated sweep, written to field 12, is what the official extraction gets."""
    record = next(iter_records(FIXTURES / "town_lidar.tfrecord")).data
    scene = ScenarioProto.FromString(record)
    frames = list(scene.compressed_frame_laser_data)
    assert len(frames) == int(CASES["town/frames"][0]) == 11
    assert CASES["town/frames_with_lasers"].tolist() == [10]
    labels = np.frombuffer(scene.mgtr_lidar_sweep.labels, np.uint8)
    sweep = sweep_from_frames(frames, labels, scene.mgtr_lidar_sweep.time_index)
    extrinsic = sweep.geometry.extrinsic
    vehicle = sweep.points[:, :3].astype(np.float64) @ extrinsic[:3, :3].T + extrinsic[:3, 3]
    assert len(vehicle) == len(CASES["town/xyz1"]) > 20_000
    np.testing.assert_allclose(vehicle, CASES["town/xyz1"], atol=1e-4, rtol=0)
    np.testing.assert_allclose(sweep.points[:, 3], CASES["town/features1"][:, 1], atol=1e-6)
    assert len(CASES["town/xyz2"]) == 0                        # our LiDAR has one return
    ours = frame_points(frames[10])                 # our decoder, through the pixel poses
    first = ours.select(ours.return_index == 1)
    np.testing.assert_allclose(first.xyz, CASES["town/xyz1"], atol=1e-4, rtol=0)
    np.testing.assert_allclose(np.c_[first.range, first.intensity, first.elongation],
                               CASES["town/features1"], atol=1e-6, rtol=0)


def test_simulated_scene_round_trips_through_field_12(tmp_path, town_scene):
    path = tmp_path / "scene.tfrecord"
    write_scenarios(path, [town_scene])
    (back,) = read_scenarios(path)
    assert scenarios_equal(back, town_scene)        # points bit for bit, labels, geometry
    msg = ScenarioProto.FromString(next(iter_records(path)).data)
    assert len(msg.compressed_frame_laser_data) == town_scene.lidar.time_index + 1
    assert not msg.mgtr_lidar_sweep.points_xyzi     # the points live in field 12 only
    assert encode_scenario(back) == encode_scenario(town_scene)


def test_split_and_merge_give_the_scene_back(town_scene):
    record = encode_scenario(town_scene)
    motion, lidar = split_record(record)
    assert not decode_scenario(motion).has_lidar
    merged = merge_records(motion, lidar)
    assert scenarios_equal(decode_scenario(merged), town_scene)
    with pytest.raises(FieldError, match="already holds LiDAR"):
        merge_records(merged, lidar)
    other = ScenarioProto.FromString(lidar)
    other.scenario_id = "someone-else"
    with pytest.raises(FieldError, match="someone-else"):
        merge_records(motion, other.SerializeToString())


def test_real_womd_lidar_frames_are_kept_and_read(town_scene):
    """A scene with field 12 and no labels of ours (as real WOMD-LiDAR): the frames are kept
    byte for byte, and the sweep is every laser's first return in the vehicle frame."""
    motion, lidar = split_record(encode_scenario(town_scene))
    real = ScenarioProto.FromString(lidar)
    real.ClearField("mgtr_lidar_sweep")
    scene = decode_scenario(merge_records(motion, real.SerializeToString()))
    assert scene.compressed_frame_laser_data == list(real.compressed_frame_laser_data)
    assert not scene.lidar.labelled and scene.lidar.geometry is None
    np.testing.assert_allclose(scene.lidar.points_world(), town_scene.lidar.points_world(),
                               atol=1e-4)
    again = ScenarioProto.FromString(encode_scenario(scene))
    assert list(again.compressed_frame_laser_data) == list(real.compressed_frame_laser_data)
    assert not again.HasField("mgtr_lidar_sweep")


def test_corrupt_range_image_names_frame_and_laser(town_scene):
    msg = ScenarioProto.FromString(encode_scenario(town_scene))
    frame = parse_frame(msg.compressed_frame_laser_data[10], "f")
    frame.lasers[0].ri_return1.range_image_delta_compressed = b"not zlib"
    msg.compressed_frame_laser_data[10] = frame.SerializeToString()
    with pytest.raises(FieldError) as error:
        decode_scenario(msg.SerializeToString())
    assert "compressed_frame_laser_data[10].lasers[0] (TOP).ri_return1" in str(error.value)


def test_labels_that_do_not_match_the_points_are_refused(town_scene):
    msg = ScenarioProto.FromString(encode_scenario(town_scene))
    msg.mgtr_lidar_sweep.labels = msg.mgtr_lidar_sweep.labels[:-1]
    msg.mgtr_lidar_sweep.num_points -= 1
    with pytest.raises(FieldError, match="labels in mgtr_lidar_sweep"):
        decode_scenario(msg.SerializeToString())


# ------------------------------------------------------------------ the command line
@pytest.fixture()
def town_file(tmp_path, town_scene):
    path = tmp_path / "town.tfrecord"
    write_scenarios(path, [town_scene])
    return path


def test_info_reports_frames_and_lasers(town_file, town_scene, capsys):
    import json

    from mgtr_ref.cli import main
    assert main(["info", str(town_file), "--json"]) == 0
    (summary,) = json.loads(capsys.readouterr().out)
    assert summary["lidar_frames"] == 11
    assert summary["lidar_lasers_per_frame"] == [[]] * 10 + [["TOP"]]
    assert summary["lidar_points"] == len(town_scene.lidar.points)


def test_split_then_merge_lidar_gives_the_same_file(tmp_path, town_file, capsys):
    from mgtr_ref.cli import main
    assert main(["split-lidar", "--data", str(town_file), "--out", str(tmp_path / "s")]) == 0
    motion = tmp_path / "s" / "motion" / town_file.name
    lidar = tmp_path / "s" / "lidar" / town_file.name
    assert main(["merge-lidar", "--motion", str(motion), "--lidar", str(lidar),
                 "--out", str(tmp_path / "m")]) == 0
    assert "merged LiDAR into 1 scenario(s)" in capsys.readouterr().out
    assert (tmp_path / "m" / town_file.name).read_bytes() == town_file.read_bytes()
    # a LiDAR file given as motion, or motion given as LiDAR: refused, nothing written
    assert main(["merge-lidar", "--motion", str(motion), "--lidar", str(motion),
                 "--out", str(tmp_path / "x")]) == 2
    assert "not a LiDAR record" in capsys.readouterr().err
    assert main(["merge-lidar", "--motion", str(town_file), "--lidar", str(lidar),
                 "--out", str(tmp_path / "x")]) == 2
    assert "holds LiDAR already" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_merge_lidar_names_missing_scenarios(tmp_path, town_scene, capsys):
    from dataclasses import replace

    from mgtr_ref.cli import main
    from mgtr_ref.io.tfrecord import TFRecordWriter
    other = replace(town_scene, scenario_id="other-scene")
    with TFRecordWriter(tmp_path / "motion.tfrecord") as writer:
        for scene in (town_scene, other):
            writer.write(split_record(encode_scenario(scene))[0])
    with TFRecordWriter(tmp_path / "lidar.tfrecord") as writer:
        writer.write(split_record(encode_scenario(town_scene))[1])
    args = ["merge-lidar", "--motion", str(tmp_path / "motion.tfrecord"),
            "--lidar", str(tmp_path / "lidar.tfrecord"), "--out", str(tmp_path / "out")]
    assert main(args) == 2
    assert "1 motion scenario(s) have no LiDAR record: other-scene" in capsys.readouterr().err
    assert main(args + ["--allow-missing"]) == 0
    assert "1 scenario(s) kept without LiDAR: other-scene" in capsys.readouterr().out
    merged = read_scenarios(tmp_path / "out" / "motion.tfrecord")
    assert [s.has_lidar for s in merged] == [True, False]


def test_lidar_export_writes_the_documented_arrays(tmp_path, town_file, town_scene, capsys):
    from mgtr_ref.cli import main
    from mgtr_ref.io.lidar_files import EXPORT_ARRAYS
    out = tmp_path / "points.npz"
    assert main(["lidar", str(town_file), "--out", str(out)]) == 0
    saved = np.load(out)
    assert tuple(saved.files) == EXPORT_ARRAYS and int(saved["frame"]) == 10
    sweep = town_scene.lidar
    np.testing.assert_array_equal(saved["label"], sweep.labels)
    np.testing.assert_array_equal(np.c_[saved["row"], saved["col"]], sweep.pixels)
    world = np.c_[saved["x"], saved["y"], saved["z"]].astype(np.float64)
    world = world @ saved["pose"][:3, :3].T + saved["pose"][:3, 3]
    np.testing.assert_allclose(world, sweep.points_world(), atol=2e-4)
    assert set(saved["laser"].tolist()) == {LaserName.TOP}
    assert main(["lidar", str(town_file), "--frame", "11", "--out", str(out)]) == 2
    assert "has frames 0 to 10" in capsys.readouterr().err


def test_predict_runs_on_unlabelled_womd_lidar(tmp_path, town_scene):
    """A scene as real WOMD-LiDAR gives it (field 12, none of our labels) goes through
    ``predict`` unchanged: the extractor needs no labels."""
    from mgtr_ref.cli import main
    from mgtr_ref.io.tfrecord import TFRecordWriter
    msg = ScenarioProto.FromString(encode_scenario(town_scene))
    msg.ClearField("mgtr_lidar_sweep")
    with TFRecordWriter(tmp_path / "real.tfrecord") as writer:
        writer.write(msg.SerializeToString())
    (scene,) = read_scenarios(tmp_path / "real.tfrecord")
    assert not scene.lidar.labelled and len(scene.lidar.points) == len(town_scene.lidar.points)
    np.testing.assert_allclose(scene.lidar.points[:, :3], town_scene.lidar.points[:, :3],
                               atol=1e-4)                          # top-laser frame, like ours
    assert main(["predict", "--checkpoint", "pretrained", "--data",
                 str(tmp_path / "real.tfrecord"), "--out", str(tmp_path / "p.npz")]) == 0
    assert np.load(tmp_path / "p.npz")["trajectory"].shape[1:] == (6, 80, 2)


def test_eleven_frame_scenes_hold_a_sweep_per_step(tmp_path, town_scene):
    """``lidar_frames=11``: a sweep at every step of the first 1.1 s, as WOMD-LiDAR has; the
    current one is the same sweep as with one frame, and the scene round-trips exactly."""
    from mgtr_ref.io.womd_lidar import frame_pose, lasers_per_frame
    from mgtr_ref.town.simulate import SimulationConfig, town_scenes
    (scene,) = town_scenes(0, 11, SimulationConfig(scenes_per_town=1, lidar_frames=11))[1]
    np.testing.assert_array_equal(scene.lidar.points, town_scene.lidar.points)
    write_scenarios(tmp_path / "s.tfrecord", [scene])
    (back,) = read_scenarios(tmp_path / "s.tfrecord")
    assert scenarios_equal(back, scene)
    assert lasers_per_frame(back) == [["TOP"]] * 11
    sdc = scene.tracks.states[scene.sdc_track_index]
    for t, blob in enumerate(back.compressed_frame_laser_data):
        pose = frame_pose(parse_frame(blob, "f"), "f")
        np.testing.assert_allclose(pose[:2, 3], sdc[t, :2], atol=2.0 ** -13)   # the car at t
        assert len(frame_points(blob).xyz) > 20_000
    with pytest.raises(ValueError, match="lidar_frames must be 1 or 11"):
        town_scenes(0, 11, SimulationConfig(scenes_per_town=1, lidar_frames=5))
