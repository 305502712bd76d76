"""Model inputs (Sec. III-A): agent frame, agent and map polylines, LiDAR voxels, search,
batches."""
import copy
from dataclasses import replace

import numpy as np
import pytest

from mgtr_ref.inputs import config as input_config
from mgtr_ref.inputs.agent_polylines import ACCELERATION, VELOCITY, agent_polylines, target_frame
from mgtr_ref.inputs.context_search import nearest_tokens, search_centre
from mgtr_ref.inputs.frames import AgentFrame
from mgtr_ref.inputs.lidar_voxels import lidar_voxels, pool
from mgtr_ref.inputs.map_polylines import map_polylines, resample
from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.inputs.sample_cache import SampleCache
from mgtr_ref.scenario import LaneCenter, LidarSweep, Scenario


def moved(scene: Scenario, angle: float, shift) -> Scenario:
    """The same scene, rotated by ``angle`` about the origin and translated by ``shift``."""
    s = copy.deepcopy(scene)
    c, si = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -si], [si, c]])
    st = s.tracks.states
    st[..., :2] = st[..., :2] @ rot.T + shift[:2]
    st[..., 2] += shift[2]
    st[..., 6] = st[..., 6] + angle
    st[..., 7:9] = st[..., 7:9] @ rot.T
    for f in s.map_features:
        pts = f.position[None] if hasattr(f, "position") else (
            f.polygon if hasattr(f, "polygon") else f.polyline)
        pts[..., :2] = pts[..., :2] @ rot.T + shift[:2]
        pts[..., 2] += shift[2]
    pose = np.eye(4)
    pose[:2, :2], pose[:3, 3] = rot, shift
    s.lidar = LidarSweep(s.lidar.points, s.lidar.labels, pose @ s.lidar.sensor_to_world,
                         s.lidar.time_index)
    return s


def test_agent_frame_round_trip():
    frame = AgentFrame(np.array([10.0, -5.0, 1.0]), 0.7)
    pts = np.random.default_rng(0).normal(size=(5, 3)) * 20
    local = frame.points(pts)
    np.testing.assert_allclose(frame.to_world(local[:, :2]), pts[:, :2], atol=1e-4)
    # The agent's own heading direction becomes +x.
    np.testing.assert_allclose(frame.vectors(np.array([np.cos(0.7), np.sin(0.7)])), [1, 0],
                               atol=1e-6)


def test_agent_polylines_by_hand(sample_scene):
    cfg = input_config.tiny()
    target = sample_scene.tracks_to_predict[0].track_index
    agents = agent_polylines(sample_scene, target, cfg)
    assert agents.track_indices[0] == target and agents.features.shape[1:] == (11, 30)
    now = agents.features[0, -1]
    np.testing.assert_allclose(now[:3], 0.0, atol=1e-5)                # at the origin
    np.testing.assert_allclose(now[6:8], [0.0, 1.0], atol=1e-6)        # heading 0: sin, cos
    speed = np.hypot(*sample_scene.tracks.states[target, 10, 7:9])
    np.testing.assert_allclose(now[8:10], [speed, 0.0], atol=1e-4)     # velocity along +x
    assert now[15] == 1.0 and agents.features[1:, :, 15].max() == 0.0  # target flag
    assert (agents.features[~agents.mask] == 0).all()                  # zero padding
    # Nearest agents first after the target.
    d = np.linalg.norm(agents.positions[1:, :2], axis=1)
    assert (np.diff(d) >= -1e-4).all()


def _matched(a, b, kind: str):
    """a's and b's tokens of one kind, b's reordered to match a's by granularity and position
    (equidistant tokens may swap places in the nearest-first order)."""
    feats = "map_points" if kind == "map" else "lidar_features"
    key_a = getattr(a, f"{kind}_positions") + 1e4 * getattr(a, f"{kind}_granularity")[:, None]
    key_b = getattr(b, f"{kind}_positions") + 1e4 * getattr(b, f"{kind}_granularity")[:, None]
    d = np.linalg.norm(key_a[:, None] - key_b[None], axis=-1)
    return getattr(a, feats), getattr(b, feats)[d.argmin(1)]


def test_rotating_and_translating_the_world_changes_no_input(sample_scene):
    # Keep every token, so that no tie at the selection boundary can differ.
    cfg = replace(input_config.tiny(), num_map_tokens=10 ** 6, num_lidar_tokens=10 ** 6)
    other = moved(sample_scene, 1.1, np.array([250.0, -80.0, 3.0]))
    for a, b in zip(scene_samples(sample_scene, cfg), scene_samples(other, cfg), strict=True):
        np.testing.assert_allclose(a.agent_features, b.agent_features, atol=2e-3)
        np.testing.assert_allclose(a.agent_future, b.agent_future, atol=2e-3)
        np.testing.assert_allclose(*_matched(a, b, "map"), atol=2e-3)
        np.testing.assert_allclose(*_matched(a, b, "lidar"), atol=2e-3)


def test_map_resampling_and_granularities():
    pts = resample(np.array([[0.0, 0, 0], [20.0, 0, 0]]), 0.5, closed=False)
    assert len(pts) == 41 and np.allclose(np.diff(pts[:, 0]), 0.5)
    lane = LaneCenter(id=7, polyline=np.array([[0.0, 0, 0], [20.0, 0, 0]]), speed_limit_mph=30)

    class Scene:  # the fields map_polylines reads
        map_features = [lane]
        current_time_index = 10
        signals = type("S", (), {"at": lambda self, t: np.zeros(0, int),
                                 "lane_id": np.zeros(0), "state": np.zeros(0)})()
    maps = map_polylines(Scene(), input_config.paper())
    # 41 points: 5 polylines of 10 (the last has 1) and 3 of 20 (the last has 1).
    assert np.bincount(maps.granularity).tolist() == [5, 3]
    assert maps.point_mask.sum(1).tolist() == [10, 10, 10, 10, 1, 20, 20, 1]
    np.testing.assert_allclose(maps.points[0, :10, 6], 30 * 0.44704, rtol=1e-6)  # speed m/s
    np.testing.assert_allclose(maps.positions[0], [2.25, 0, 0])                   # mean point


def test_voxel_pooling_averages_non_empty_voxels():
    """Four non-empty 0.4 m voxels of one 0.8 m cell, in two height bins: pooling runs over
    length and width only, so each height bin keeps its own pooled voxel."""
    keys = np.array([[0, 0, 3], [1, 0, 3], [0, 1, 3], [1, 1, 4]])
    feats = np.zeros((4, 57), np.float32)
    feats[:, 0] = [1.0, 3.0, 5.0, 7.0]                                   # a learned feature
    feats[[0, 1], 32 + 17] = 1.0                                         # ROAD one-hot
    feats[[2, 3], 32 + 0] = 1.0                                          # CAR one-hot
    feats[:, 54:57] = (keys + 0.5) * 0.4                                 # centres
    pooled_keys, pooled = pool(keys, feats, 2)
    assert pooled_keys.tolist() == [[0, 0, 3], [0, 0, 4]]                # x, y merged; z kept
    np.testing.assert_allclose(pooled[:, 0], [3.0, 7.0])                 # mean of 1, 3, 5
    np.testing.assert_allclose(pooled[0, 32 + 17], 2 / 3, rtol=1e-6)     # ROAD fraction
    np.testing.assert_allclose(pooled[0, 54:57], [0.3333, 0.3333, 1.4], atol=1e-3)
    four_keys, _ = pool(keys, feats, 4)
    assert len(four_keys) == 2


def test_lidar_voxels_of_a_sweep(sample_scene):
    voxels = lidar_voxels(sample_scene.lidar, input_config.paper())
    counts = np.bincount(voxels.granularity)
    assert len(counts) == 2 and counts[0] > counts[1] > 0               # 0.8 m finer than 1.6 m
    assert np.isfinite(voxels.features).all()


def test_context_search_by_hand():
    cfg = input_config.paper()
    pos, heading = np.array([0.0, 0.0]), 0.0
    fast = search_centre(pos, heading, np.array([15.0, 0.0]), cfg)
    still = search_centre(pos, heading, np.array([0.0, 0.0]), cfg)
    np.testing.assert_allclose(fast, [60.0, 0.0])                      # 4 s x 15 m/s
    np.testing.assert_allclose(still, [0.0, 0.0])
    fixed = input_config.InputConfig(context_search="fixed_offset")
    np.testing.assert_allclose(search_centre(pos, np.pi / 2, np.zeros(2), fixed), [0.0, 30.0],
                               atol=1e-9)
    # Without the motion-aware search the LiDAR is searched around the agent, the map ahead;
    # with it, both kinds share the projected centre.
    moving = (np.array([5.0, 1.0]), np.pi / 2, np.array([0.0, 15.0]))
    np.testing.assert_allclose(search_centre(*moving, fixed, "lidar"), [5.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(search_centre(*moving, fixed, "map"), [5.0, 31.0], atol=1e-9)
    np.testing.assert_allclose(search_centre(*moving, cfg, "lidar"),
                               search_centre(*moving, cfg, "map"))
    with pytest.raises(ValueError, match="kind"):
        search_centre(*moving, cfg, "agents")
    tokens = np.array([[0.0, 0], [10, 0], [50, 0], [61, 1], [100, 0]])
    assert nearest_tokens(tokens, fast, 2).tolist() == [3, 2]
    assert nearest_tokens(tokens, still, 2).tolist() == [0, 1]
    assert nearest_tokens(tokens, still, 9).tolist() == [0, 1, 2, 3, 4]


def test_collate_pads_and_masks(sample_scene):
    cfg = input_config.tiny()
    samples = scene_samples(sample_scene, cfg)
    batch = collate(samples, cfg)
    assert batch.map_points.shape[:2] == (len(samples), cfg.num_map_tokens)
    assert batch.lidar_features.shape[:2] == (len(samples), cfg.num_lidar_tokens)
    assert batch.agent_token_mask.sum(1).tolist() == [len(s.agent_types) for s in samples]
    assert (batch.agent_features[~batch.agent_token_mask] == 0).all()


def test_cache_returns_the_same_samples(sample_scene, tmp_path):
    cfg = input_config.tiny()
    cache = SampleCache(tmp_path, cfg)
    first = cache.samples(sample_scene)
    again = SampleCache(tmp_path, cfg).samples(sample_scene)
    assert len(list(cache.directory.glob("*.zip"))) == 1
    for a, b in zip(first, again, strict=True):
        for name in ("agent_features", "map_points", "lidar_features", "track_id"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    other = SampleCache(tmp_path, input_config.paper())
    assert other.directory != cache.directory                          # keyed by config


def test_bad_config_values_are_refused():
    with pytest.raises(ValueError, match="context_search"):
        input_config.InputConfig(context_search="ahead")


def test_context_search_on_a_scene(sample_scene):
    """The kept tokens are exactly the nearest to the search centre; the two searches differ."""
    cfg = replace(input_config.tiny(), num_map_tokens=40)
    fixed = replace(cfg, context_search="fixed_offset")
    maps = map_polylines(sample_scene, cfg)
    spread = {}
    for c in (cfg, fixed):
        for sample, req in zip(scene_samples(sample_scene, c), sample_scene.tracks_to_predict,
                               strict=True):
            state = sample_scene.tracks.states[req.track_index, 10]
            centre = search_centre(state[:2], float(state[6]), state[7:9], c)
            frame = target_frame(sample_scene, req.track_index)
            kept = np.linalg.norm(frame.to_world(sample.map_positions[:, :2]) - centre, axis=1)
            every = np.sort(np.linalg.norm(maps.positions[:, :2] - centre, axis=1))
            np.testing.assert_allclose(np.sort(kept), every[: c.num_map_tokens], atol=1e-3)
            spread[c.context_search, req.track_index] = np.linalg.norm(
                sample.map_positions[:, :2], axis=1).mean()              # distance from agent
    for req in sample_scene.tracks_to_predict:
        speed = np.hypot(*sample_scene.tracks.states[req.track_index, 10, 7:9])
        if speed < 1.0:  # slow agents see context around them, not 30 m ahead
            assert spread["motion_aware", req.track_index] < spread["fixed_offset",
                                                                    req.track_index]


def test_collate_names_an_empty_batch():
    with pytest.raises(ValueError, match="no samples"):
        collate([])


def test_acceleration_uses_valid_pairs_only(sample_scene):
    """A history gap gives no jump: accelerations come from valid consecutive steps, and the
    first step of a run copies the pair that starts there."""
    scene = copy.deepcopy(sample_scene)
    cfg = input_config.tiny()
    target = scene.tracks_to_predict[0].track_index
    now = scene.current_time_index
    first = now - cfg.history_steps + 1
    scene.tracks.valid[target, first + 3] = False                       # a gap at step 3
    scene.tracks.states[target, first + 3] = 0.0                        # as WOMD pads it
    feats = agent_polylines(scene, target, cfg).features[0]              # (T_h, 30)
    acc = feats[:, ACCELERATION]
    assert np.abs(acc).max() < 10.0                                     # no 60-70 m/s² jump
    np.testing.assert_allclose(acc[3], 0.0)                              # the padded step
    np.testing.assert_allclose(acc[4], acc[5])                           # first after the gap
    np.testing.assert_allclose(acc[0], acc[1])                           # first of the history
    vel = feats[:, VELOCITY]
    np.testing.assert_allclose(acc[6], (vel[6] - vel[5]) / 0.1, rtol=1e-5, atol=1e-5)


def test_collate_knows_every_field():
    """Every field of AgentSample has a collate rule (a new field cannot be silently dropped)."""
    from dataclasses import fields

    from mgtr_ref.inputs.sample import SCALAR_FIELDS, TOKEN_KIND, AgentSample

    names = {f.name for f in fields(AgentSample)} - {"scenario_id"}
    assert names == set(SCALAR_FIELDS) | set(TOKEN_KIND)


def test_cache_is_keyed_by_content_and_survives_a_corrupt_entry(sample_scene, tmp_path):
    """Two scenes with one id (another seed or split) get separate entries; an unreadable
    entry is recomputed, with a warning, instead of failing or serving wrong samples."""
    cfg = input_config.tiny()
    cache = SampleCache(tmp_path, cfg)
    other = copy.deepcopy(sample_scene)
    target = other.tracks_to_predict[0].track_index
    other.tracks.states[target, :, 0] += 5.0                            # same id, moved
    a, b = cache.samples(sample_scene), cache.samples(other)
    assert len(list(cache.directory.glob("*.zip"))) == 2
    assert not np.array_equal(a[0].map_positions, b[0].map_positions)
    entry = cache.path(sample_scene)
    entry.write_bytes(entry.read_bytes()[:100])                          # torn by hand
    with pytest.warns(UserWarning, match="unreadable"):
        again = cache.samples(sample_scene)
    np.testing.assert_array_equal(again[0].agent_features, a[0].agent_features)
