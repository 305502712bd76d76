"""File-level WOMD reading and writing: TFRecord framing plus the two record layouts.

A file's layout (``Scenario`` protos or the older ``tf.Example``) is detected from its first
record, unless given. Deviations from the paper: none (not part of the paper).

Taught in notebook 01 (``notebooks/01_scenes.ipynb``).
"""
from __future__ import annotations

import glob
import json
import os
import re
from pathlib import Path
from typing import Iterable, Iterator, Literal

import numpy as np

from mgtr_ref.io.tfrecord import (RecordError, SkipReport, TFRecordWriter, iter_records,
                                  warn_skipped)
from mgtr_ref.io.womd_scenario import FieldError, decode_scenario, encode_scenario
from mgtr_ref.io.womd_tf_example import decode_tf_example, is_tf_example
from mgtr_ref.scenario import STATE_FIELDS, Scenario

Layout = Literal["auto", "scenario", "tf_example"]


def _first_bad(values: np.ndarray) -> tuple | None:
    """Index of the first non-finite value, or None."""
    bad = np.argwhere(~np.isfinite(values))
    return tuple(int(i) for i in bad[0]) if len(bad) else None


def check_finite(scenario: Scenario) -> None:
    """Raise ``FieldError`` naming the first NaN or infinite value the model would read: a
    state of a valid track step, a map point, a LiDAR point or its pose (invalid steps are
    WOMD padding and may hold anything)."""
    tracks = scenario.tracks
    states = np.where(tracks.valid[..., None], tracks.states, 0.0)                # (A, L, 9)
    bad = _first_bad(states)
    if bad is not None:
        a, t, c = bad
        raise FieldError(f"tracks[{a}] (id {int(tracks.ids[a])}).states[{t}].{STATE_FIELDS[c]}",
                         f"{tracks.states[bad]} at a valid step (scenario "
                         f"{scenario.scenario_id})")
    for i, feature in enumerate(scenario.map_features):
        for name in ("polyline", "polygon", "position"):
            points = getattr(feature, name, None)
            if points is not None and _first_bad(np.asarray(points, np.float64)) is not None:
                raise FieldError(f"map_features[{i}] (id {feature.id}).{name}",
                                 f"non-finite coordinates (scenario {scenario.scenario_id})")
    if scenario.lidar is not None:
        for name in ("points", "sensor_to_world"):
            bad = _first_bad(np.asarray(getattr(scenario.lidar, name), np.float64))
            if bad is not None:
                raise FieldError(f"lidar.{name}{list(bad)}",
                                 f"non-finite value (scenario {scenario.scenario_id})")


def _visible_shards(paths) -> list[Path]:
    """TFRecord-looking files, without hidden ones and unfinished ``*.part`` writes."""
    return sorted(p for p in paths if p.is_file() and not p.name.startswith(".")
                  and not p.name.endswith(".part"))


# A folder's TFRecord files: NAME.tfrecord, NAME.tfrecords or shards NAME.tfrecord-00000-of-00007
# (not notes.tfrecord.bak).
TFRECORD_NAME = re.compile(r".+\.tfrecords?(-\d+-of-\d+)?")


def _manifest_files(manifest: Path) -> list[Path]:
    """The files a ``simulate`` manifest lists, each a plain name in the manifest's folder."""
    try:
        listing = json.loads(manifest.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{manifest}: not a JSON manifest ({error})") from None
    files = listing.get("files") if isinstance(listing, dict) else None
    if not isinstance(files, list) or not all(isinstance(n, str) for n in files):
        raise ValueError(f"{manifest}: a manifest is a JSON object whose 'files' is a list of "
                         "file names")
    for name in files:
        if Path(name).name != name or name in ("", ".", "..") or name.startswith("."):
            raise ValueError(f"{manifest}: lists {name!r}, which is not a file of its folder "
                             "(a manifest names the files beside it)")
    return [manifest.parent / name for name in files]


def _file_key(path: Path) -> tuple[int, int]:
    """One key per file, whatever name or link reaches it."""
    stat = path.stat()
    return stat.st_dev, stat.st_ino


def scenario_files(args: Iterable[str | os.PathLike], flag: str = "--data") -> list[Path]:
    """The TFRecord files that command-line inputs name, in order, each once.

    Each input is a file; a directory (a ``mgtr-ref simulate`` folder gives the files its
    manifests list; any other gives its ``*.tfrecord*`` files); or a glob pattern
    (``"shards/training.tfrecord-*"``). Hidden files and ``*.part`` files are never taken.
    A file reached twice (two names, a symlink, a hard link) is taken once, under its first
    name. An input that names nothing is a ``FileNotFoundError`` naming ``flag`` and the
    input."""
    out: list[Path] = []
    seen: set[tuple[int, int]] = set()
    for arg in args:
        path = Path(arg)
        if path.is_file():
            found = [path]
        elif path.is_dir():
            for journal in sorted(path.glob(".simulate-*.swap.json")):
                split = journal.name[len(".simulate-"): -len(".swap.json")]
                raise ValueError(f"{flag} {path}: a simulate run was stopped while it swapped "
                                 f"in its split {split!r}, so the folder holds a mix of two "
                                 f"splits; run mgtr-ref simulate --out {path} --split {split} "
                                 "again: it completes the swap first")
            manifests = sorted(path.glob("manifest_*.json"))
            listed = [f for m in manifests for f in _manifest_files(m)]
            missing = [str(f) for f in listed if not f.exists()]
            if missing:
                raise FileNotFoundError(f"{flag} {path}: its manifest lists {missing[0]}, which "
                                        "is missing (an interrupted copy?)")
            found = listed or _visible_shards(p for p in path.iterdir()
                                              if TFRECORD_NAME.fullmatch(p.name))
        elif glob.has_magic(str(arg)):
            found = _visible_shards(Path(p) for p in glob.glob(str(arg)))
        else:
            raise FileNotFoundError(f"{flag} {arg}: no such file or directory")
        if not found:
            raise FileNotFoundError(f"{flag} {arg}: no TFRecord files there")
        for f in found:
            key = _file_key(f)
            if key not in seen:
                seen.add(key)
                out.append(f)
    return out


def iter_scenarios(path: str | os.PathLike, layout: Layout = "auto",
                   report: SkipReport | None = None) -> Iterator[Scenario]:
    """Yield the scenarios of a WOMD TFRecord file, one record in memory at a time.

    Raises ``RecordError`` (file, record index, byte offset, and the field where it applies) at
    the first bad record. Passing a ``report`` opts in to skipping bad records instead: each is
    noted in it, a warning says how many were skipped, and the good ones are still yielded.
    """
    decode = None
    for record in iter_records(path, report):
        if decode is None:
            if layout == "auto":
                layout = "tf_example" if is_tf_example(record.data) else "scenario"
            decode = decode_tf_example if layout == "tf_example" else decode_scenario
        try:
            scenario = decode(record.data)
            check_finite(scenario)
        except FieldError as error:
            failure = RecordError(path, record.index, record.offset, str(error))
            if report is None:
                raise failure from None
            report.skipped.append(failure)
            continue
        if report is not None:
            report.records_read += 1
        yield scenario
    if report is not None:
        warn_skipped(report, path)


def read_scenarios(path: str | os.PathLike, layout: Layout = "auto",
                   report: SkipReport | None = None) -> list[Scenario]:
    """All scenarios of a file as a list (see ``iter_scenarios``)."""
    return list(iter_scenarios(path, layout, report))


def read_scenario(path: str | os.PathLike, scenario_id: str | None = None) -> Scenario:
    """One scenario of a file: the one with ``scenario_id``, or the first."""
    for scenario in iter_scenarios(path):
        if scenario_id is None or scenario.scenario_id == scenario_id:
            return scenario
    raise KeyError(f"{path}: no scenario with id {scenario_id!r}" if scenario_id
                   else f"{path}: the file holds no scenario")


def scenario_ids(path: str | os.PathLike) -> list[str]:
    """The ids of every scenario in a file, in file order."""
    return [s.scenario_id for s in iter_scenarios(path)]


def write_scenarios(path: str | os.PathLike, scenarios: Iterable[Scenario]) -> int:
    """Write scenarios as a WOMD ``Scenario`` TFRecord file; returns how many were written.

    The file appears only once every scenario is written: on any error a file already at
    ``path`` is left untouched and no partial file remains.
    """
    with TFRecordWriter(path) as writer:
        for scenario in scenarios:
            writer.write(encode_scenario(scenario))
    return writer.num_records
