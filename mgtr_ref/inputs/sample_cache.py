"""The on-disk sample cache: ``scene_samples`` computed once per scene and input config, read
back one sample at a time, and an index per TFRecord file that lets a run find its samples
without parsing the scenes again.

Layout under the cache root::

    <config key>/<scenario id>-<content digest>.zip    one scene's samples
    <config key>/index/<file digest>.json              one TFRecord file's scenes

``<config key>`` hashes the cache version, the input config and the LiDAR extractor's weights;
``<content digest>`` hashes everything the samples are made from (``content_digest``), so two
scenes with one id never share an entry and a changed scene is never served stale samples.

**A scene's entry** is a zip archive of stored (uncompressed) members: ``layout.json`` (the
scenario id, every ``AgentSample`` field's name and dtype, and each sample's array shapes) and
one member per sample, ``0``, ``1``, ..., holding that sample's arrays, concatenated in field
order and compressed with zlib. Reading sample ``i`` decompresses member ``i`` only, about
0.6 ms for the ``small`` inputs against 4 ms for the ``.npz`` of one member per array that
version 6 wrote (its header parsing dominated: 17 headers a sample). Memory stays bounded by
the file: a member is at most the archive's size, and decompression stops at the bytes the
layout declares.

**A file's index** lists, for every scene of one TFRecord file in order, its entry's name, its
sample count and its training endpoints (``endpoints_by_type``, for the intention goals). It
is keyed by the SHA-1 of the file's bytes (a third of a second per 300 MB), written after a
pass read the whole file, and used only when every entry it names exists: a warm run then
opens no scene at all.

Taught in notebook 09 (``notebooks/09_gmm_losses_nms.ipynb``).

Deviations from the paper: none (the paper does not describe its data pipeline).
"""
from __future__ import annotations

import hashlib
import json
import zipfile
import zlib
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np

from mgtr_ref.inputs.config import InputConfig
from mgtr_ref.inputs.sample import AgentSample, _shared, scene_samples
from mgtr_ref.lidar_net.extractor import weights_id
from mgtr_ref.scenario import Scenario
from mgtr_ref.utils import atomic_file

CACHE_VERSION = 7  # bump when the preprocessing or the entry format changes
ARRAY_FIELDS = tuple(f.name for f in fields(AgentSample) if f.name != "scenario_id")
# What scene_samples writes, field by field: (dtype, number of axes).
FORMATS = {"agent_features": ("float32", 3), "agent_mask": ("bool", 2),
           "agent_positions": ("float32", 2), "agent_types": ("int64", 1),
           "agent_future": ("float32", 3), "agent_future_mask": ("bool", 2),
           "map_points": ("float32", 3), "map_point_mask": ("bool", 2),
           "map_granularity": ("int64", 1), "map_positions": ("float32", 2),
           "lidar_features": ("float32", 2), "lidar_granularity": ("int64", 1),
           "lidar_positions": ("float32", 2), "origin": ("float64", 1), "heading": ("float64", 0),
           "track_id": ("int64", 0), "track_index": ("int64", 0)}
DTYPES = {name: np.dtype(dtype) for name, (dtype, _) in FORMATS.items()}
Entry = tuple[str, int]   # (entry file, number of samples): what SampleCache.load needs


class CacheError(ValueError):
    """An entry or index that cannot be read (names the file and what is wrong)."""


class SampleCache:
    """On-disk cache of ``scene_samples`` for one input config (module docstring)."""

    def __init__(self, root, config: InputConfig):
        self.config = config
        key = hashlib.sha1(repr((CACHE_VERSION, asdict(config), weights_id())).encode()
                           ).hexdigest()[:12]
        self.directory = Path(root) / key
        self.directory.mkdir(parents=True, exist_ok=True)

    def path(self, scenario: Scenario, shared: dict | None = None) -> Path:
        """``<id>-<content digest>.zip`` of ``scenario`` (``shared``: as in ``entry``): the id
        with anything but ASCII letters, digits, ``-`` and ``_`` replaced, cut to 100
        characters (the digest keeps entries apart), so any id makes a valid file name."""
        safe = "".join(c if (c.isascii() and c.isalnum()) or c in "-_" else "_"
                       for c in scenario.scenario_id)[:100]
        digest = _shared({} if shared is None else shared, ("digest",), content_digest,
                         scenario)
        return self.directory / f"{safe}-{digest}.zip"

    def samples(self, scenario: Scenario) -> list[AgentSample]:
        """Cached samples of ``scenario``, computed and written on the first request (and
        again if the cached file cannot be read)."""
        path, count = self.entry(scenario)
        return [self.load(path, i) for i in range(count)]

    def entry(self, scenario: Scenario, shared: dict | None = None) -> Entry:
        """(entry file, number of samples) of ``scenario``, computed first if missing or
        unreadable (with a warning). ``shared``: as in ``scene_samples``, for filling several
        caches from one scenario."""
        import warnings

        shared = {} if shared is None else shared
        path = self.path(scenario, shared)
        if path.exists():
            try:
                return str(path), len(read_layout(path)["samples"])
            except CacheError as exc:
                warnings.warn(f"{exc}; recomputing", stacklevel=2)
        return str(path), write_entry(path, scene_samples(scenario, self.config, shared),
                                      scenario.scenario_id)

    @staticmethod
    def load(path, index: int) -> AgentSample:
        """Sample ``index`` of an entry written by this class (decompresses that sample only)."""
        return read_sample(Path(path), index)

    # -- the per-file index ------------------------------------------------------------
    def index_path(self, file_digest: str) -> Path:
        return self.directory / "index" / f"{file_digest}.json"

    def read_index(self, file_digest: str) -> list[tuple[Entry, list]] | None:
        """The scenes of the TFRecord file with this digest, as (entry, endpoints) pairs, if
        indexed and every entry it names is there; else None."""
        path = self.index_path(file_digest)
        try:
            scenes = json.loads(path.read_text())["scenes"]
            out = [((str(self.directory / name), int(count)), endpoints)
                   for name, count, endpoints in scenes]
        except (OSError, ValueError, KeyError, TypeError):
            return None                      # missing, torn or foreign: parse the file
        if any(not Path(entry).exists() for (entry, _), _ in out):
            return None
        return out

    def write_index(self, file_digest: str, scenes: list[tuple[Entry, list]]) -> None:
        """Record a whole file's scenes (entries and endpoints), atomically."""
        path = self.index_path(file_digest)
        path.parent.mkdir(exist_ok=True)
        rows = [[Path(entry).name, count, endpoints] for (entry, count), endpoints in scenes]
        with atomic_file(path) as fh:
            fh.write(json.dumps({"version": CACHE_VERSION, "scenes": rows}).encode())


def file_digest(path) -> str:
    """SHA-1 of a file's bytes (the key of its index), read in 4 MiB blocks."""
    h = hashlib.sha1()
    with open(path, "rb") as fh:
        while block := fh.read(1 << 22):
            h.update(block)
    return h.hexdigest()


def write_entry(path: Path, samples: list[AgentSample], scenario_id: str) -> int:
    """Write one scene's samples as an entry (module docstring), atomically; returns their
    count."""
    layout = {"version": CACHE_VERSION, "scenario_id": scenario_id,
              "fields": [[name, DTYPES[name].str] for name in ARRAY_FIELDS],
              "samples": [[list(np.shape(getattr(s, name))) for name in ARRAY_FIELDS]
                          for s in samples]}
    with atomic_file(path) as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_STORED) as archive:
        archive.writestr("layout.json", json.dumps(layout))
        for i, sample in enumerate(samples):
            raw = b"".join(np.ascontiguousarray(getattr(sample, name), DTYPES[name]).tobytes()
                           for name in ARRAY_FIELDS)
            archive.writestr(str(i), zlib.compress(raw, 1))   # level 1: 6 is 10 % smaller
    return len(samples)


def read_layout(path: Path, archive: zipfile.ZipFile | None = None) -> dict:
    """An entry's layout, checked: this version's fields and dtypes, shapes of non-negative
    integers of each field's rank. Raises ``CacheError`` naming the file."""
    try:
        if archive is None:
            with zipfile.ZipFile(path) as opened:
                return read_layout(path, opened)
        layout = json.loads(archive.read("layout.json"))
        expected = [[name, DTYPES[name].str] for name in ARRAY_FIELDS]
        if layout.get("version") != CACHE_VERSION or layout.get("fields") != expected:
            raise CacheError(f"sample cache {path}: written by another version")
        ranks = [FORMATS[name][1] for name in ARRAY_FIELDS]
        for shapes in layout["samples"]:
            if ([len(shape) for shape in shapes] != ranks or not all(
                    type(d) is int and d >= 0 for shape in shapes for d in shape)):
                raise CacheError(f"sample cache {path}: malformed layout")
        return layout
    except CacheError:
        raise
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as exc:
        raise CacheError(f"sample cache {path}: unreadable ({type(exc).__name__}: {exc})"
                         ) from exc


def read_sample(path: Path, index: int) -> AgentSample:
    """Sample ``index`` of the entry ``path``; a ``CacheError`` names the file and sample."""
    try:
        with zipfile.ZipFile(path) as archive:
            layout = read_layout(path, archive)
            shapes = layout["samples"][index]
            sizes = [int(np.prod(s, dtype=np.int64)) * DTYPES[n].itemsize
                     for n, s in zip(ARRAY_FIELDS, shapes, strict=True)]
            inflate = zlib.decompressobj()
            raw = inflate.decompress(archive.read(str(index)), sum(sizes) + 1)
    except CacheError:
        raise
    except (OSError, ValueError, KeyError, IndexError, EOFError, zipfile.BadZipFile,
            zlib.error) as exc:
        raise CacheError(f"sample cache {path}: sample {index} unreadable "
                         f"({type(exc).__name__}: {exc}); delete the file to recompute it"
                         ) from exc
    if len(raw) != sum(sizes) or not inflate.eof:
        raise CacheError(f"sample cache {path}: sample {index} holds {len(raw):,} bytes, its "
                         f"layout declares {sum(sizes):,}; delete the file to recompute it")
    arrays, start = {}, 0
    buffer = bytearray(raw)                                 # writable arrays
    for name, shape, size in zip(ARRAY_FIELDS, shapes, sizes, strict=True):
        arrays[name] = np.frombuffer(buffer, DTYPES[name], size // DTYPES[name].itemsize,
                                     start).reshape(shape)
        start += size
    return AgentSample(scenario_id=str(layout["scenario_id"]), **arrays)


def content_digest(scenario: Scenario) -> str:
    """16 hex digits of SHA-1 over everything the samples are made from: the id, the tracks,
    the tracks to predict, the map, the signals and the LiDAR sweep."""
    h = hashlib.sha1(scenario.scenario_id.encode())
    t = scenario.tracks
    for array in (t.ids, t.object_types, t.states, t.valid, scenario.timestamps_seconds,
                  np.array([(r.track_index, r.difficulty) for r in scenario.tracks_to_predict]),
                  np.array([scenario.current_time_index, scenario.sdc_track_index]),
                  scenario.signals.step, scenario.signals.lane_id, scenario.signals.state,
                  scenario.signals.stop_point):
        h.update(np.ascontiguousarray(array).tobytes())
    for feature in scenario.map_features:
        h.update(repr(type(feature).__name__).encode())
        for value in vars(feature).values():
            h.update(np.ascontiguousarray(value).tobytes() if isinstance(value, np.ndarray)
                     else repr(value).encode())
    if scenario.lidar is not None:
        for array in (scenario.lidar.points, scenario.lidar.labels,
                      scenario.lidar.sensor_to_world):
            h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()[:16]
