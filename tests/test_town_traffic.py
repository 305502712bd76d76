"""Sample-town traffic (SUMO in process) and its cutting into WOMD scenarios."""
import numpy as np
import pytest

from mgtr_ref.io import read_scenarios, write_scenarios
from mgtr_ref.scenario import ObjectType, scenarios_equal
from mgtr_ref.town.network import TownSpec, build_network, load_network
from mgtr_ref.town.scenes import scenes_from_log
from mgtr_ref.town.traffic import DemandSpec, simulate_traffic
from mgtr_ref.town.womd_map import network_map

DEMAND = DemandSpec(duration=40.0, warmup=30.0, cars_per_minute=40, bikes_per_minute=10,
                    walkers_per_minute=30, buses_per_minute=3, trucks_per_minute=3,
                    construction_zones=1, seed=2)


@pytest.fixture(scope="module")
def town(tmp_path_factory):
    spec = TownSpec("test", layout="grid", size=4, lanes=2, bike_lanes=True, speed=13.9, seed=4)
    path = build_network(spec, tmp_path_factory.mktemp("town"))
    net = load_network(path)
    return path, net, simulate_traffic(path, net, DEMAND)


def test_traffic_is_deterministic(town):
    path, net, log = town
    again = simulate_traffic(path, net, DEMAND)
    assert again.agent_ids == log.agent_ids
    np.testing.assert_array_equal(again.states, log.states)


def test_every_kind_of_agent_moves(town):
    _, _, log = town
    assert {"car", "truck", "bus", "bike", "walker"} <= set(log.kinds)
    assert len(log.parked) > 0 and len(log.closed_lanes) == 1


def test_vehicle_motion_is_physical(town):
    _, _, log = town
    vehicle = np.array([k in ("car", "truck", "bus", "bike") for k in log.kinds])
    s, v = log.states[vehicle], log.valid[vehicle]
    both = v[:, 1:] & v[:, :-1]
    step = np.linalg.norm(np.diff(s[..., :2], axis=1), axis=-1)[both]
    speed = np.hypot(s[..., 7], s[..., 8])
    assert speed[v].max() < 13.9 * 1.35                                  # near the limit
    assert step.max() < 13.9 * 1.35 * 0.1 + 0.3                          # no teleports
    moving = both & (speed[:, 1:] > 3.0)
    d = np.diff(s[..., :2], axis=1)[moving]
    motion = np.arctan2(d[:, 1], d[:, 0])
    heading = s[:, 1:, 6][moving]
    off = np.abs((motion - heading + np.pi) % (2 * np.pi) - np.pi)
    assert np.percentile(off, 99) < 0.3                                  # heading follows motion


def test_scenes_look_like_womd(town, tmp_path):
    path, net, log = town
    features, table, _ = network_map(net, np.random.default_rng(0))
    scenes = scenes_from_log(log, features, table, "test", np.random.default_rng(0), 3)
    assert scenes
    target_types = set()
    for scene in scenes:
        assert scene.num_steps == 91 and scene.current_time_index == 10
        assert scene.tracks.valid[scene.sdc_track_index].all()
        assert 1 <= len(scene.tracks_to_predict) <= 8
        for r in scene.tracks_to_predict:
            assert scene.tracks.valid[r.track_index, [10, 90]].all()
            assert r.track_index != scene.sdc_track_index
        chosen = {int(scene.tracks.object_types[r.track_index]) for r in scene.tracks_to_predict}
        eligible = scene.tracks.valid[:, 10] & scene.tracks.valid[:, 90]
        eligible[scene.sdc_track_index] = False
        present = {int(t) for t in scene.tracks.object_types[eligible]}
        assert chosen == present & {1, 2, 3} or len(chosen) == 8     # balanced over types
        target_types |= chosen
        sdc = scene.tracks.states[scene.sdc_track_index, :, :2]
        far = np.linalg.norm(scene.tracks.states[..., :2] - sdc[None], axis=-1) > 80.0 + 1e-6
        assert not (scene.tracks.valid & far).any()                      # 80 m neighbourhood
        assert scene.signals.num_steps == 91 and len(scene.signals.step) > 0
    assert ObjectType.VEHICLE in target_types
    write_scenarios(tmp_path / "s.tfrecord", scenes)
    assert all(scenarios_equal(a, b) for a, b in zip(read_scenarios(tmp_path / "s.tfrecord"),
                                                     scenes, strict=True))


def test_simulate_is_deterministic_whatever_the_workers(tmp_path):
    from mgtr_ref.cli import main

    for workers, name in ((1, "a"), (2, "b")):
        assert main(["simulate", "--scenes", "2", "--seed", "3", "--split", "samples",
                     "--workers", str(workers), "--out", str(tmp_path / name)]) == 0
    a = (tmp_path / "a" / "samples.tfrecord-00000-of-00001").read_bytes()
    assert a == (tmp_path / "b" / "samples.tfrecord-00000-of-00001").read_bytes()
    scenes = read_scenarios(tmp_path / "a" / "samples.tfrecord-00000-of-00001")
    assert len(scenes) == 2 and all(s.lidar is not None and len(s.lidar.points) > 1000
                                    for s in scenes)
    import json
    manifest = json.loads((tmp_path / "a" / "manifest_samples.json").read_text())
    assert manifest["scenes"] == 2 and manifest["seed"] == 3 and manifest["towns"]
    assert "ROAD" in manifest["lidar_points_per_class"]


def test_pedestrians_walk_where_pedestrians_may_and_at_walking_speed(town):
    from mgtr_ref.town.world import CELL, _fill_polygon, _paint

    _, net, log = town
    walker = np.array([k == "walker" for k in log.kinds])
    s, v = log.states[walker], log.valid[walker]
    both = v[:, 1:] & v[:, :-1]
    step = np.linalg.norm(np.diff(s[..., :2], axis=1), axis=-1)[both]
    assert step.max() <= 0.3 and np.hypot(s[..., 7], s[..., 8])[v].max() < 3.0
    (x0, y0), (x1, y1) = net.getBBoxXY()
    origin = np.array([x0 - 40, y0 - 40])
    allowed = np.zeros((int((y1 - y0 + 80) / CELL) + 1, int((x1 - x0 + 80) / CELL) + 1), np.uint8)
    for edge in net.getEdges(withInternal=True):  # sidewalks, crossings, walking areas + 1 m
        for lane in edge.getLanes():
            if lane.allows("pedestrian") and not lane.allows("passenger"):
                shape = np.asarray(lane.getShape())[:, :2]
                if edge.getFunction() == "walkingarea":
                    _fill_polygon(allowed, origin, shape, 1)
                _paint(allowed, origin, shape, lane.getWidth() / 2 + 1.0, 1)
    ij = np.floor((s[v][:, :2] - origin) / CELL).astype(int)
    assert (allowed[ij[:, 1], ij[:, 0]] == 1).all()


def test_vehicles_stop_at_red_lights_and_stats_are_sane(town):
    from mgtr_ref.town.stats import red_light_entries, traffic_statistics

    _, net, log = town
    features, table, _ = network_map(net, np.random.default_rng(0))
    entries = red_light_entries(log, table, features)
    assert entries["junction_entries_at_signals"] > 20
    assert entries["entries_against_red"] <= 0.02 * entries["junction_entries_at_signals"]
    stats = traffic_statistics(log)
    assert stats["walker"]["speed_p99"] < 2.5 and stats["car"]["speed_p99"] < 19.0
    assert stats["car"]["accel_p99"] < 6.0 and stats["car"]["heading_error_p99_deg"] < 20


def test_lidar_ground_under_walkers_is_walkable(town):
    from mgtr_ref.town.stats import pedestrian_surfaces
    from mgtr_ref.town.world import Boxes, World, ground_raster

    _, net, log = town
    features, _, _ = network_map(net, np.random.default_rng(0))
    origin, ground = ground_raster(net, features)
    world = World(origin, ground, Boxes(np.zeros((0, 7)), np.zeros(0, np.uint8)))
    where = pedestrian_surfaces(log, world, features)
    assert where["elsewhere"] < 0.03 and where["walkable_ground"] > 0.6


def test_traffic_merges_around_construction_zones(town):
    _, net, log = town
    (lane_id, start, end), = log.works
    shape = np.asarray(net.getLane(lane_id).getShape())[:, :2]
    arc = np.r_[0, np.cumsum(np.linalg.norm(np.diff(shape, axis=0), axis=1))]
    s = np.linspace(start + 2, end - 2, 20)
    stretch = np.stack([np.interp(s, arc, shape[:, 0]), np.interp(s, arc, shape[:, 1])], 1)
    vehicle = np.array([k in ("car", "truck", "bus") for k in log.kinds])
    xy = log.states[vehicle][log.valid[vehicle]][:, :2]
    d = np.linalg.norm(xy[:, None] - stretch[None], axis=-1).min(1)
    assert (d > 1.0).all()                              # nobody drives through the works
    assert not any(a.startswith("works") for a in log.agent_ids)   # the blocker is not an agent


def test_recorded_variables_are_tracis():
    import libsumo

    from mgtr_ref.town import traffic

    for name in ("VAR_POSITION3D", "VAR_ANGLE", "VAR_SPEED", "VAR_ROAD_ID", "VAR_LANE_INDEX"):
        assert getattr(traffic, name) == getattr(libsumo.constants, name), name


def test_shards_are_written_as_they_fill(tmp_path):
    from mgtr_ref.town.simulate import _ShardWriter

    scene = read_scenarios("data_samples/handmade_intersection.tfrecord")[0]
    writer = _ShardWriter(tmp_path, "val", total=5, size=2)
    writer.add([scene] * 3)      # one full shard on disk, one scene waiting
    assert sorted(p.name for p in tmp_path.iterdir()) == ["val.tfrecord-00000-of-00003"]
    writer.add([scene] * 2)      # the last scene completes the split: everything is written
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [f"val.tfrecord-0000{k}-of-00003" for k in range(3)]
    assert [len(read_scenarios(tmp_path / n)) for n in names] == [2, 2, 1]
    assert writer.written == 5
    assert writer.counts["tracks_per_type"] == {
        k: 5 * v for k, v in _types(scene).items()}


def _types(scene) -> dict:
    from collections import Counter

    return dict(Counter(ObjectType(int(t)).name for t in scene.tracks.object_types))


def test_every_sample_scene_has_an_agent_to_predict():
    scenes = read_scenarios("data_samples/town/samples.tfrecord-00000-of-00001")
    assert len(scenes) == 16
    assert all(1 <= len(s.tracks_to_predict) <= 8 for s in scenes)


def test_a_rerun_replaces_its_split_and_a_failed_one_leaves_it(tmp_path, monkeypatch):
    """Rerunning a split into a used folder leaves exactly the new shards and manifest (and
    the other splits); a run that fails midway, or was killed, leaves the old split as it
    was, and its hidden leftovers are never read as data."""
    import json

    from mgtr_ref.lidar_net.pretrain import tfrecords
    from mgtr_ref.town import simulate as sim

    config = sim.SimulationConfig(scenes_per_town=2, scenes_per_shard=1)
    sim.simulate(tmp_path, 2, seed=3, split="val", config=config, progress=False)
    sim.simulate(tmp_path, 1, seed=3, split="test", config=config, progress=False)
    first = sorted(p.name for p in tmp_path.iterdir())
    assert first == ["manifest_test.json", "manifest_val.json", "test.tfrecord-00000-of-00001",
                     "val.tfrecord-00000-of-00002", "val.tfrecord-00001-of-00002"]
    ids = [s.scenario_id for f in tfrecords(tmp_path) for s in read_scenarios(f)]
    assert ids[0].startswith("test-s3-town") and ids[1].startswith("val-s3-town")
    assert len(set(ids)) == 3

    killed = tmp_path / ".simulate-val-killed.part"          # what a SIGKILL leaves behind
    killed.mkdir()
    (killed / "val.tfrecord-00000-of-00009").write_bytes(b"half a shard")
    (tmp_path / ".val.tfrecord-00000-of-00002.xyz.part").write_bytes(b"torn")
    before = {p.name: p.read_bytes() for p in tmp_path.glob("val*")}

    def fail(out, *args):
        (out / "val.tfrecord-00000-of-00001").write_bytes(b"new but unfinished")
        raise RuntimeError("SUMO stopped")

    monkeypatch.setattr(sim, "_simulate_into", fail)
    with pytest.raises(RuntimeError, match="SUMO stopped"):
        sim.simulate(tmp_path, 1, seed=4, split="val", config=config, progress=False)
    assert {p.name: p.read_bytes() for p in tmp_path.glob("val*")} == before
    assert not killed.exists()                                # the leftover was cleared
    assert not list(tmp_path.glob(".simulate-*"))
    listed = json.loads((tmp_path / "manifest_val.json").read_text())["files"]
    assert [f.name for f in tfrecords(tmp_path)] == ["test.tfrecord-00000-of-00001", *listed]
    monkeypatch.undo()

    sim.simulate(tmp_path, 1, seed=4, split="val", config=config, progress=False)
    assert sorted(p.name for p in tmp_path.glob("val*")) == ["val.tfrecord-00000-of-00001"]
    assert json.loads((tmp_path / "manifest_val.json").read_text())["seed"] == 4
    assert (tmp_path / "test.tfrecord-00000-of-00001").exists()  # the other split stays


def test_directory_readers_skip_hidden_and_unfinished_files(tmp_path):
    from mgtr_ref.lidar_net.pretrain import tfrecords

    scene = read_scenarios("data_samples/handmade_intersection.tfrecord")[:1]
    write_scenarios(tmp_path / "a.tfrecord", scene)
    write_scenarios(tmp_path / ".a.tfrecord.tmp", scene)
    write_scenarios(tmp_path / "b.tfrecord.part", scene)
    assert [f.name for f in tfrecords(tmp_path)] == ["a.tfrecord"]
