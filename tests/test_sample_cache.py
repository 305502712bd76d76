"""The sample cache's entry format and per-file index (issue 29): samples read back equal,
a crafted or damaged entry is refused by name without allocating what it claims, and a warm
run finds its samples without opening a scene."""
import json
import shutil
import zipfile
import zlib

import numpy as np
import pytest

import mgtr_ref.training.data as data_module
from mgtr_ref.inputs.sample import scene_samples
from mgtr_ref.inputs.sample_cache import CacheError, SampleCache, file_digest
from mgtr_ref.model.intention_goals import endpoints_by_type
from mgtr_ref.model.mgtr import ablation, tiny
from mgtr_ref.training import prepare, read_all

SAMPLES = "data_samples/handmade_intersection.tfrecord"


def _equal(a, b):
    assert a.scenario_id == b.scenario_id
    for name, value in vars(a).items():
        if name != "scenario_id":
            np.testing.assert_array_equal(getattr(b, name), value, err_msg=name)
            assert getattr(b, name).dtype == value.dtype, name


def test_an_entry_gives_back_every_sample_exactly_and_writable(tmp_path, sample_scene):
    config = ablation(tiny(), "motion_aware_search").inputs
    cache = SampleCache(tmp_path, config)
    path, count = cache.entry(sample_scene)
    direct = scene_samples(sample_scene, config)
    assert count == len(direct) and path.endswith(".zip")
    assert all(len(s.lidar_features) for s in direct)               # LiDAR tokens too
    for i, want in enumerate(direct):
        got = SampleCache.load(path, i)
        _equal(want, got)
        got.map_points[0, 0, 0] = 1.0                               # not a read-only view


def _rewrite(path, layout=None, member=None, data=None):
    """Copy the entry at ``path`` with its layout or one member replaced."""
    with zipfile.ZipFile(path) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    if layout is not None:
        members["layout.json"] = json.dumps(layout(json.loads(members["layout.json"])))
    if member is not None:
        members[member] = data
    with zipfile.ZipFile(path, "w") as archive:
        for name, value in members.items():
            archive.writestr(name, value)


def test_a_crafted_or_damaged_entry_is_refused_by_name(tmp_path, sample_scene):
    cache = SampleCache(tmp_path, tiny().inputs)
    path, _ = cache.entry(sample_scene)
    clean = tmp_path / "clean.zip"
    shutil.copy(path, clean)

    def huge(layout):                                # claims 10^12 map tokens
        layout["samples"][0][6] = [10 ** 12, 20, 31]
        return layout

    _rewrite(path, layout=huge)
    with pytest.raises(CacheError, match=r"sample 0 holds .* declares"):
        SampleCache.load(path, 0)                    # stops at what the layout declares
    shutil.copy(clean, path)
    _rewrite(path, member="1", data=zlib.compress(b"short"))
    with pytest.raises(CacheError, match="sample 1 holds 5 bytes"):
        SampleCache.load(path, 1)
    shutil.copy(clean, path)
    _rewrite(path, layout=lambda layout: {**layout, "version": 6})
    with pytest.raises(CacheError, match="another version"):
        SampleCache.load(path, 0)
    path_bytes = clean.read_bytes()
    (tmp_path / "torn.zip").write_bytes(path_bytes[: len(path_bytes) // 2])
    with pytest.raises(CacheError, match="torn.zip.*delete the file"):
        SampleCache.load(tmp_path / "torn.zip", 0)
    with pytest.warns(UserWarning, match="recomputing"):              # entry() heals it
        cache.entry(sample_scene)
    _equal(scene_samples(sample_scene, tiny().inputs)[0], SampleCache.load(path, 0))


def test_a_warm_prepare_reads_the_index_without_opening_a_scene(tmp_path, monkeypatch):
    config = tiny().inputs
    cache = SampleCache(tmp_path, config)
    entries, endpoints, _ = prepare([SAMPLES], cache)
    assert cache.index_path(file_digest(SAMPLES)).exists()
    want = endpoints_by_type(read_all([SAMPLES]))

    def refused(path):
        raise AssertionError(f"{path} was opened")

    monkeypatch.setattr(data_module, "iter_scenarios", refused)
    again, again_endpoints, _ = prepare([SAMPLES], cache)
    assert again == entries
    for kind, points in want.items():                 # the goals' input, to the last bit
        np.testing.assert_array_equal(again_endpoints[kind], points)
        np.testing.assert_array_equal(endpoints[kind], points)
    first_two, _, _ = prepare([SAMPLES], cache, limit=2)
    assert first_two == entries[:2]
    monkeypatch.undo()
    other = SampleCache(tmp_path / "other", config)                 # an empty cache
    monkeypatch.setattr(data_module, "iter_scenarios", refused)
    with pytest.raises(AssertionError, match="was opened"):         # not indexed there
        prepare([SAMPLES], cache, also=[other])


def test_an_index_is_not_trusted_past_a_missing_entry_or_a_changed_file(tmp_path):
    cache = SampleCache(tmp_path / "cache", tiny().inputs)
    entries, _, _ = prepare([SAMPLES], cache)
    gone = entries[1][0]
    (tmp_path / "gone").write_bytes(open(gone, "rb").read())
    import os
    os.unlink(gone)
    assert cache.read_index(file_digest(SAMPLES)) is None
    again, _, _ = prepare([SAMPLES], cache)                         # parsed and recomputed
    assert again == entries and os.path.exists(gone)
    copy = tmp_path / "copy.tfrecord"
    copy.write_bytes(open(SAMPLES, "rb").read()[:-1] + b"\x00")     # other bytes, other key
    assert cache.read_index(file_digest(copy)) is None
    cache.index_path(file_digest(SAMPLES)).write_text("{torn")
    assert cache.read_index(file_digest(SAMPLES)) is None
    assert prepare([SAMPLES], cache)[0] == entries
