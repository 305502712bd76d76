"""The LiDAR step's positive control (``simulate --lidar-cue P``): posts only the LiDAR sees,
along the true futures of a known share of the targets."""
import json

import numpy as np
import pytest

from mgtr_ref.io import read_scenarios
from mgtr_ref.scenario import LidarClass
from mgtr_ref.town.cues import CUE_SPACING, is_cued, path_posts
from mgtr_ref.town.scenes import CURRENT, STEPS


def test_the_cued_share_is_p_and_depends_on_the_ids_alone():
    ids = [(f"town{t:04d}_{k:03d}", track) for t in range(40) for k in range(5)
           for track in range(10)]                                     # 2,000 targets
    share = np.mean([is_cued(scene, track, 0.3) for scene, track in ids])
    assert abs(share - 0.3) < 0.04
    assert not any(is_cued(scene, track, 0.0) for scene, track in ids)
    assert all(is_cued(scene, track, 1.0) for scene, track in ids)
    assert [is_cued(s, t, 0.3) for s, t in ids[:50]] == [is_cued(s, t, 0.3) for s, t in ids[:50]]
    smaller = {(s, t) for s, t in ids if is_cued(s, t, 0.1)}             # nested: P=0.1 of 0.3
    assert smaller <= {(s, t) for s, t in ids if is_cued(s, t, 0.3)}


def test_posts_stand_every_spacing_along_the_future_path():
    states = np.zeros((STEPS, 9))
    states[:, 0] = np.arange(STEPS) * 0.5 - CURRENT * 0.5                 # 5 m/s along x
    states[:, 2], states[:, 5] = 0.75, 1.5                               # on the road
    valid = np.ones(STEPS, bool)
    valid[50:60] = False                                                 # a gap: bridged
    posts = path_posts(states, valid)
    arc = states[STEPS - 1, 0]                                           # from x = 0 at CURRENT
    assert len(posts) == int(arc // CUE_SPACING)
    np.testing.assert_allclose(posts[:, 0], CUE_SPACING * np.arange(1, len(posts) + 1))
    np.testing.assert_allclose(posts[:, [1, 2, 6]], 0.0)                # on the path, ground
    valid[CURRENT] = False
    assert len(path_posts(states, valid)) == 0                           # no current position


@pytest.fixture(scope="module")
def cued_and_plain(tmp_path_factory):
    from mgtr_ref.cli import main

    out = tmp_path_factory.mktemp("cues")
    for name, p in (("plain", "0"), ("cued", "1")):
        assert main(["simulate", "--scenes", "2", "--seed", "3", "--split", "samples",
                     "--scenes-per-town", "2", "--workers", "1", "--lidar-cue", p,
                     "--out", str(out / name)]) == 0
    return out


def test_cues_change_the_lidar_only_and_stand_on_every_target_future(cued_and_plain):
    read = lambda name: read_scenarios(                                  # noqa: E731
        cued_and_plain / name / "samples.tfrecord-00000-of-00001")
    plain, cued = read("plain"), read("cued")
    manifest = json.loads((cued_and_plain / "cued" / "manifest_samples.json").read_text())
    assert "lidar_cued" not in json.loads(
        (cued_and_plain / "plain" / "manifest_samples.json").read_text())
    for a, b in zip(plain, cued, strict=True):
        assert a.scenario_id == b.scenario_id
        np.testing.assert_array_equal(a.tracks.states, b.tracks.states)   # traffic unchanged
        assert len(a.map_features) == len(b.map_features)
        ids = b.tracks.ids
        assert manifest["lidar_cued"][b.scenario_id] == [int(ids[r.track_index])
                                                         for r in b.tracks_to_predict]
        poles = b.lidar.points_world()[b.lidar.labels == LidarClass.POLE][:, :2]
        added = len(poles) - int((a.lidar.labels == LidarClass.POLE).sum())
        assert added > 50                                        # the posts are seen
        # As many pole points as were added lie by a target's future path (posts stand on
        # it; its steps are at most 1.5 m apart, so a post is within 1 m of one of them).
        paths = np.concatenate([b.tracks.states[r.track_index, CURRENT:, :2][
            b.tracks.valid[r.track_index, CURRENT:]] for r in b.tracks_to_predict])
        gap = np.linalg.norm(poles[:, None] - paths[None], axis=-1).min(1)
        assert (gap < 1.0).sum() >= added
