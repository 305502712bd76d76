"""WOMD Scenario / tf.Example reading and writing: exact round trips, real files, bad input."""
from collections import Counter

import numpy as np
import pytest
from conftest import SAMPLE_FILE, real_file
from hypothesis import given, settings
from hypothesis import strategies as st

from mgtr_ref.io import (RecordError, SkipReport, TFRecordWriter, read_scenario, read_scenarios,
                         write_scenarios)
from mgtr_ref.io import wire
from mgtr_ref.io.womd_schema import ObjectStateProto
from mgtr_ref.io.womd_scenario import decode_scenario, encode_scenario
from mgtr_ref.samples import make_intersection_scene
from mgtr_ref.scenario import (Crosswalk, LaneCenter, RoadEdge, RoadLine, SpeedBump, StopSign,
                               scenarios_equal)


def _close(a, b, path="scene") -> list[str]:
    """The fields where two scenarios differ beyond 1e-9 (floats) or at all (the rest)."""
    import dataclasses

    if dataclasses.is_dataclass(a):
        return [d for f in dataclasses.fields(a)
                for d in _close(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")]
    if isinstance(a, np.ndarray):
        if a.shape != b.shape or a.dtype != b.dtype:
            return [path]
        same = np.allclose(a, b, rtol=0, atol=1e-9, equal_nan=True) if a.dtype.kind == "f" \
            else np.array_equal(a, b)
        return [] if same else [path]
    if isinstance(a, (list, tuple)):
        if len(a) != len(b):
            return [path]
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True))
                for d in _close(x, y, f"{path}[{i}]")]
    return [] if a == b else [path]


def test_sample_file_is_what_the_builder_makes():
    """The shipped file holds the builder's scenes. Within 1e-9 m, not bit for bit: the builder
    draws its curves with NumPy's sin and cos, whose last bit depends on the CPU's SIMD path
    (the file, made on an AVX-512 Intel CPU, differs by up to 4e-14 from an AVX2 AMD one)."""
    scenes = read_scenarios(SAMPLE_FILE)
    assert [s.scenario_id for s in scenes] == ["handmade_0000", "handmade_0001", "handmade_0002"]
    assert _close(scenes[0], make_intersection_scene(0)) == []
    assert _close(scenes[0], make_intersection_scene(1)) != []      # the comparison can fail


def test_write_then_read_is_bit_exact(tmp_path, sample_scene):
    write_scenarios(tmp_path / "s.tfrecord", [sample_scene, make_intersection_scene(5)])
    again = read_scenarios(tmp_path / "s.tfrecord")
    assert scenarios_equal(again[0], sample_scene)
    assert not scenarios_equal(again[1], sample_scene)  # the comparison can fail
    assert again[0].lidar is not None and len(again[0].lidar.points) > 1000


finite = st.floats(allow_nan=False, allow_infinity=True, width=64)


@settings(max_examples=30, deadline=None)
@given(xs=st.lists(finite, min_size=1, max_size=40), seed=st.integers(0, 2**31 - 1))
def test_arbitrary_doubles_survive_bit_for_bit(xs, seed):
    rng = np.random.default_rng(seed)
    scene = make_intersection_scene(0)
    values = np.array(xs)
    flat = scene.tracks.states[..., :3].reshape(-1)  # double fields x, y, z
    flat[rng.integers(0, flat.size, len(values))] = values
    scene.map_features[0].polyline[: len(values) % len(scene.map_features[0].polyline), 1] = -0.0
    scene.timestamps_seconds[0] = values[0]
    assert scenarios_equal(decode_scenario(encode_scenario(scene)), scene)


def test_states_decode_with_fields_missing_or_reordered():
    full = ObjectStateProto(center_x=1.5, center_y=-2.0, center_z=0.25, length=4.0, width=2.0,
                            height=1.5, heading=0.5, velocity_x=3.0, velocity_y=-1.0, valid=True)
    empty = ObjectStateProto()
    partial = ObjectStateProto(center_z=7.0, valid=False)
    blobs = [full.SerializeToString(), empty.SerializeToString(), partial.SerializeToString()]
    reordered = b"".join(blobs[0][i:i + 5] for i in (27, 32, 37))  # length, width, height...
    blobs.append(reordered + blobs[0][:27] + blobs[0][42:])
    cols = wire.decode_flat(blobs, wire.OBJECT_STATE_LAYOUT)
    assert cols["center_x"].tolist() == [1.5, 0.0, 0.0, 1.5]
    assert cols["center_z"].tolist() == [0.25, 0.0, 7.0, 0.25]
    assert cols["width"].tolist() == [2.0, 0.0, 0.0, 2.0]
    assert cols["valid"].tolist() == [1, 0, 0, 1]


def test_unknown_fields_fall_back_to_the_protobuf_parser():
    state = ObjectStateProto(center_x=3.0, valid=True).SerializeToString()
    unknown = state + bytes([0xA0, 0x01, 0x05])  # field 20 (two-byte tag), varint 5
    with pytest.raises(wire.NotFlat):
        wire.decode_flat([unknown], wire.OBJECT_STATE_LAYOUT)
    cols = wire.decode_flat_or_parse([unknown, state], wire.OBJECT_STATE_LAYOUT, ObjectStateProto)
    assert cols["center_x"].tolist() == [3.0, 3.0] and cols["valid"].tolist() == [1, 1]


def test_real_scenario_file_has_the_documented_contents():
    scene = read_scenario(real_file("motion_data_one_scenario.tfrecord"))
    assert scene.scenario_id == "637f20cafde22ff8"
    assert (scene.num_steps, scene.current_time_index, len(scene.tracks)) == (91, 10, 83)
    assert Counter(scene.tracks.object_types.tolist()) == {1: 70, 2: 10, 3: 3}
    assert scene.sdc_track_index == 82 and len(scene.tracks_to_predict) == 3
    kinds = Counter(type(f) for f in scene.map_features)
    assert len(scene.map_features) == 301
    assert kinds == {LaneCenter: 199, RoadLine: 59, RoadEdge: 28, Crosswalk: 4, SpeedBump: 3,
                     StopSign: 8}
    assert scene.signals.num_steps == 91
    lane = scene.features_of(LaneCenter)[0]
    assert lane.polyline.shape[1] == 3 and np.all(np.isfinite(lane.polyline))


def test_real_scenario_round_trips_exactly(tmp_path):
    path = real_file("motion_data_one_scenario.tfrecord")
    scene = read_scenario(path)
    write_scenarios(tmp_path / "copy.tfrecord", [scene])
    assert scenarios_equal(read_scenario(tmp_path / "copy.tfrecord"), scene)


def test_real_v12_scenario_reads():
    scene = read_scenario(real_file("womd_scenario_input.tfrecord"))
    assert scene.scenario_id == "ee519cf571686d19" and len(scene.tracks) == 257
    assert Counter(scene.tracks.object_types.tolist()) == {1: 189, 2: 68}
    assert len(scene.map_features) == 215 and not scene.has_lidar


def test_real_tf_example_reads_into_the_same_container():
    scene = read_scenario(real_file("motion_data_one_example.tfrecord"))
    assert (scene.num_steps, scene.current_time_index) == (91, 10)
    assert scene.scenario_id == "a3bb37c25ce56418"
    assert len(scene.tracks_to_predict) == 8 and scene.tracks.valid[:, 10].any()
    sdc = scene.sdc_track_index
    assert scene.tracks.valid[sdc, 10]
    assert {type(f) for f in scene.map_features} >= {LaneCenter, RoadLine, RoadEdge}
    assert scene.signals.num_steps == 91 and len(scene.signals.step) > 0
    assert scene.timestamps_seconds[10] == pytest.approx(1.0, abs=0.01)


def test_tf_example_read_as_scenario_is_refused_with_field():
    path = real_file("motion_data_one_example.tfrecord")
    from mgtr_ref.io import iter_scenarios

    with pytest.raises(RecordError, match=r"record 0 \(byte offset 0\).*(scenario_id|Scenario)"):
        list(iter_scenarios(path, layout="scenario"))


def test_record_that_is_not_a_scenario(tmp_path):
    path = tmp_path / "junk.tfrecord"
    with TFRecordWriter(path) as writer:
        writer.write(b"\xff\xff\xff definitely not a proto")
    with pytest.raises(RecordError, match=r"junk.tfrecord: record 0 \(byte offset 0\)"):
        read_scenarios(path)


def test_scenario_without_valid_agents_is_refused(tmp_path, sample_scene):
    scene = make_intersection_scene(0)
    scene.tracks.valid[:] = False
    data = encode_scenario(sample_scene)
    path = tmp_path / "novalid.tfrecord"
    with pytest.raises(ValueError, match="no agent is valid"):
        encode_scenario(scene)  # the writer refuses it too
    scene_bytes = bytearray(data)
    with TFRecordWriter(path) as writer:
        writer.write(data)
        writer.write(_invalidate_all_states(bytes(scene_bytes)))
    with pytest.raises(RecordError, match=r"record 1 .*tracks.states.valid.*no agent is valid"):
        read_scenarios(path)


def _invalidate_all_states(data: bytes) -> bytes:
    """The same record with every ``valid`` flag cleared, edited at the protobuf level."""
    from mgtr_ref.io.womd_schema import ScenarioProto

    msg = ScenarioProto.FromString(data)
    for track in msg.tracks:
        states = [ObjectStateProto.FromString(b) for b in track.states]
        for state in states:
            state.valid = False
        del track.states[:]
        track.states.extend(s.SerializeToString() for s in states)
    return msg.SerializeToString()


def test_skip_mode_reads_the_good_scenarios_and_warns(tmp_path, sample_scene):
    path = tmp_path / "mixed.tfrecord"
    with TFRecordWriter(path) as writer:
        writer.write(encode_scenario(sample_scene))
        writer.write(b"\xff\xfe garbage")
        writer.write(encode_scenario(make_intersection_scene(1)))
    report = SkipReport()
    with pytest.warns(UserWarning, match="skipped 1 corrupt record"):
        scenes = read_scenarios(path, report=report)
    assert [s.scenario_id for s in scenes] == ["handmade_0000", "handmade_0001"]
    assert report.records_read == 2 and report.skipped[0].index == 1


def test_failed_write_keeps_the_old_file(tmp_path, sample_scene):
    path = tmp_path / "scenes.tfrecord"
    write_scenarios(path, [sample_scene])
    before = path.read_bytes()

    def scenes():
        yield make_intersection_scene(1)
        raise RuntimeError("generator failed half way")

    with pytest.raises(RuntimeError):
        write_scenarios(path, scenes())
    assert path.read_bytes() == before and len(list(tmp_path.iterdir())) == 1
