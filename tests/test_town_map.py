"""Sample-town road networks (SUMO netgenerate/netconvert) and their WOMD maps."""
import numpy as np
import pytest

from mgtr_ref.io import read_scenarios, write_scenarios
from mgtr_ref.scenario import (Crosswalk, LaneCenter, LaneType, RoadLine, RoadLineType, Scenario,
                               SignalStates, StopSign, Tracks, scenarios_equal)
from mgtr_ref.town.network import TownSpec, build_network, load_network, random_town
from mgtr_ref.town.womd_map import drivable, network_map


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    spec = TownSpec("grid", layout="grid", size=4, lanes=2, bike_lanes=True, seed=3)
    net = load_network(build_network(spec, tmp_path_factory.mktemp("net")))
    features, signals, lane_ids = network_map(net, np.random.default_rng(0), 0.2)
    return net, features, signals, lane_ids


def test_networks_are_deterministic_and_varied(tmp_path):
    spec = random_town(np.random.default_rng(5), "t")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a, b = build_network(spec, tmp_path / "a"), build_network(spec, tmp_path / "b")

    def body(path):  # the file without its header comment (date, paths)
        text = path.read_text()
        return text[text.index("<net "):]
    assert body(a) == body(b)
    for layout in ("grid", "spider", "random"):
        spec = TownSpec(f"t_{layout}", layout=layout, size=5, lanes=2, seed=1)
        net = load_network(build_network(spec, tmp_path))
        kinds = {n.getType() for n in net.getNodes()}
        functions = {e.getFunction() for e in net.getEdges(withInternal=True)}
        assert {"traffic_light", "allway_stop"} <= kinds, (layout, kinds)
        assert {"crossing", "walkingarea", "internal"} <= functions


def test_lanes_connect_through_junctions(grid):
    net, features, _, _ = grid
    lanes = {f.id: f for f in features if isinstance(f, LaneCenter)}
    junction = [f for f in lanes.values() if f.interpolating]
    assert junction and len(junction) < len(lanes)
    for lane in lanes.values():
        for e in lane.exit_lanes:
            assert lane.id in lanes[int(e)].entry_lanes                  # symmetric links
            gap = np.linalg.norm(lanes[int(e)].polyline[0, :2] - lane.polyline[-1, :2])
            assert gap < 1.0, (lane.id, int(e), gap)
        step = np.linalg.norm(np.diff(lane.polyline[:, :2], axis=0), axis=1)
        assert step.max() <= 0.5 + 1e-6                                  # WOMD-like spacing


def test_map_has_no_sidewalks_but_has_bike_lanes_lines_and_crosswalks(grid):
    net, features, _, lane_ids = grid
    for sumo_id in lane_ids:
        lane = net.getLane(sumo_id)
        assert drivable(lane) and not (lane.allows("pedestrian") and not lane.allows("bicycle"))
    types = {f.lane_type for f in features if isinstance(f, LaneCenter)}
    assert LaneType.BIKE_LANE in types and LaneType.SURFACE_STREET in types
    lines = {f.line_type for f in features if isinstance(f, RoadLine)}
    assert {RoadLineType.BROKEN_SINGLE_WHITE, RoadLineType.SOLID_DOUBLE_YELLOW,
            RoadLineType.SOLID_SINGLE_WHITE} <= lines
    assert sum(isinstance(f, Crosswalk) for f in features) > 0
    stops = [f for f in features if isinstance(f, StopSign)]
    allway = [n for n in net.getNodes() if n.getType() == "allway_stop"]
    approaches = [e for n in allway for e in n.getIncoming()
                  if e.getFunction() == "" and any(drivable(lane) for lane in e.getLanes())]
    assert len(stops) == len(approaches) > 0


def test_every_signal_link_controls_a_junction_lane(grid):
    net, features, signals, _ = grid
    junction_ids = {f.id for f in features if isinstance(f, LaneCenter) and f.interpolating}
    lights = [n for n in net.getNodes() if n.getType() == "traffic_light"]
    assert len(signals.links) == len(lights) > 0
    for links in signals.links.values():
        assert all(feature_id in junction_ids for feature_id, _ in links.values())


def test_the_map_round_trips_through_a_womd_file(grid, tmp_path):
    _, features, _, _ = grid
    empty = Tracks(np.zeros(1, np.int32), np.ones(1, np.int32), np.zeros((1, 91, 9)),
                   np.ones((1, 91), bool))
    scene = Scenario("town", np.arange(91) * 0.1, 10, empty, 0, [], np.zeros(0, np.int32),
                     features, SignalStates(91, np.zeros(0, np.int32), np.zeros(0, np.int64),
                                            np.zeros(0, np.int32), np.zeros((0, 3))))
    write_scenarios(tmp_path / "town.tfrecord", [scene])
    assert scenarios_equal(read_scenarios(tmp_path / "town.tfrecord")[0], scene)


def test_footpaths_cross_blocks_but_are_not_in_the_map(grid):
    net, features, _, lane_ids = grid
    paths = [e for e in net.getEdges() if e.getID().startswith("footpath")]
    assert paths and all(lane.allows("pedestrian") and not lane.allows("passenger")
                         for e in paths for lane in e.getLanes())
    assert not any(i.startswith("footpath") for i in lane_ids)
    # No map feature runs along the middle of a footpath.
    for e in paths:
        mid = np.mean(np.asarray(e.getShape())[:, :2], axis=0)
        nearest = min(np.linalg.norm(f.polyline[:, :2] - mid, axis=1).min()
                      for f in features if isinstance(f, (LaneCenter, RoadLine)))
        assert nearest > 5.0


def test_some_roads_are_curved(tmp_path):
    spec = TownSpec("curvy", layout="grid", size=4, lanes=2, curved_fraction=0.5, seed=2)
    net = load_network(build_network(spec, tmp_path))
    bent = 0
    for edge in net.getEdges():
        shape = np.asarray(edge.getShape())[:, :2]
        if edge.getFunction() == "" and len(shape) > 2:
            chord = shape[-1] - shape[0]
            rel = shape - shape[0]
            offset = np.abs(chord[0] * rel[:, 1] - chord[1] * rel[:, 0]) / np.linalg.norm(chord)
            bent += offset.max() > 3.0                                   # metres off straight
    assert bent >= 4
