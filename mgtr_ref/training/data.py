"""A training run's data: the scenes of its TFRecord files turned into cached samples once,
then streamed by a ``torch.utils.data`` dataset in an order drawn from the seed and epoch alone.

``prepare(files, cache)`` returns the cache entries of the files' scenes, in order, and the
8 s endpoints by type that the intention goals are fitted to. A file whose scenes are all
cached is read from its index (``mgtr_ref.inputs.sample_cache``) without opening a scene; any
other file is streamed once, one scene at a time, in ``workers`` processes where asked, and
indexed for the next run. ``SampleDataset`` holds one (entry, row) pair per sample, and keeps the
samples it has read up to a memory budget (``sample_memory``), so that later epochs do not
read them again. ``epoch_batches`` is the sample order of an
epoch, a permutation of ``(seed, epoch)``, so a resumed run needs no saved sampler state.

Taught in notebook 09 (``notebooks/09_gmm_losses_nms.ipynb``).

Deviations from the paper: a batch is ``batch_size`` agent samples, not scenes (deviations
table).
"""
from __future__ import annotations

import collections
import os
import warnings
from typing import Iterable, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset
from tqdm import tqdm

from mgtr_ref.inputs.sample import AgentSample
from mgtr_ref.inputs.sample_cache import Entry, SampleCache, file_digest
from mgtr_ref.io import iter_scenarios
from mgtr_ref.model.intention_goals import GOAL_TYPES, compute_goals, endpoints_by_type
from mgtr_ref.model.mgtr import MGTRConfig
from mgtr_ref.utils import exit_with_parent


def read_all(files: Iterable) -> list:
    """Every scenario of the given TFRecord files, in order."""
    return [s for f in files for s in iter_scenarios(f)]


class SampleDataset(Dataset):
    """Agent samples read from the ``SampleCache`` on demand: memory holds one (file, row)
    pair per sample, and, up to ``keep_bytes``, the samples already read.

    Reading a sample from its entry (open, check the layout, inflate) costs about 1 ms, 6 %
    of a 1-thread ``small`` step at batch 16; a run of several epochs reads each sample once
    and keeps it while the budget lasts (``sample_memory``). Kept samples are made
    read-only, so that nothing can change what a later epoch sees; ``collate`` copies them
    into each batch. Kept samples live in this process only: with DataLoader workers,
    which are started anew every epoch, give ``keep_bytes = 0``."""

    def __init__(self, entries: list[Entry], keep_bytes: int = 0):
        self.index = [(path, i) for path, count in entries for i in range(count)]
        self.keep_bytes, self.kept_bytes = keep_bytes, 0
        self.kept: dict[int, AgentSample] = {}

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, j: int) -> AgentSample:
        sample = self.kept.get(j)
        if sample is None:
            sample = SampleCache.load(*self.index[j])
            size = sample_bytes(sample)
            if self.kept_bytes + size <= self.keep_bytes:
                for value in vars(sample).values():
                    if isinstance(value, np.ndarray):
                        value.setflags(write=False)
                self.kept[j], self.kept_bytes = sample, self.kept_bytes + size
        return sample


def sample_bytes(sample: AgentSample) -> int:
    """The bytes of a sample's arrays."""
    return sum(v.nbytes for v in vars(sample).values() if isinstance(v, np.ndarray))


def sample_memory(share: int = 1) -> int:
    """The default ``SampleDataset.keep_bytes`` of a run: an eighth of the machine's memory,
    divided among ``share`` runs side by side (0 where the OS does not tell its memory).
    The ``quick`` protocol's 2,000 ``small`` samples take about 0.7 GB."""
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):     # Windows has no sysconf
        return 0
    return max(0, total // (8 * max(share, 1)))


def prepare(files, cache: SampleCache, progress: bool = False, desc: str = "preprocess",
            limit: int | None = None, keep: bool = False, workers: int = 0,
            also: Sequence[SampleCache] = ()):
    """The cache entries of the first ``limit`` scenes of ``files`` (all if None), in order;
    the 8 s endpoints by type of their targets (for the goals); with ``keep``, the
    ``Scenario`` objects (validation needs their ground truth), else []. Files indexed in
    every cache are not opened (unless ``keep``); the others are streamed once, filling the
    caches in ``workers`` processes (0: in this one). ``also``: more caches (other inputs,
    e.g. the Table III rows) filled in the same pass, each scene read once and its map and
    LiDAR work shared (``scene_samples``)."""
    caches = [cache, *also]
    scenes: list[tuple[Entry, list]] = []            # (entry, endpoints) of each scene
    kept: list = []
    pool = _CachePool(caches, workers) if workers else None
    bar = tqdm(desc=desc, unit="scene", disable=not progress, leave=False)
    try:
        for f in files:
            left = None if limit is None else limit - len(scenes)
            if left is not None and left <= 0:
                break
            digest = file_digest(f)
            indexed = None if keep else _indexed(caches, digest)
            if indexed is None:
                rows, whole = _stream(f, caches, pool, left, kept if keep else None, bar)
                if whole:
                    for k, c in enumerate(caches):
                        c.write_index(digest, [(entries[k], ends) for entries, ends in rows])
                indexed = [(entries[0], ends) for entries, ends in rows]
            else:
                indexed = indexed[:left]
                bar.update(len(indexed))
            scenes.extend(indexed)
    finally:
        bar.close()
        if pool is not None:
            pool.close()
    return [entry for entry, _ in scenes], _by_type(ends for _, ends in scenes), kept


def _indexed(caches: list[SampleCache], digest: str) -> list[tuple[Entry, list]] | None:
    """The file's scenes from the first cache's index, if every cache has it."""
    found = [c.read_index(digest) for c in caches]
    return None if any(f is None for f in found) else found[0]


def _stream(f, caches, pool, left, kept, bar) -> tuple[list[tuple[list[Entry], list]], bool]:
    """Read file ``f`` (its first ``left`` scenes, all if None), filling every cache. Returns,
    per scene, every cache's entry and the scene's endpoints, and whether the whole file was
    read. ``kept``: a list to append the scenarios to, or None."""
    endpoints, entries, whole = [], [], True
    for scenario in iter_scenarios(f):
        if left is not None and len(endpoints) >= left:
            whole = False
            break
        endpoints.append(_endpoints(scenario))
        entries.extend([_fill(caches, scenario)] if pool is None else pool.submit(scenario))
        if kept is not None:
            kept.append(scenario)
        bar.update()
    if pool is not None:
        entries.extend(pool.drain())
    return list(zip(entries, endpoints, strict=True)), whole


def _endpoints(scenario) -> list:
    """[type, x, y] of every target's 8 s endpoint in its frame (``endpoints_by_type``)."""
    return [[kind, float(x), float(y)] for kind, points in endpoints_by_type([scenario]).items()
            for x, y in points]


def _by_type(per_scene: Iterable[list]) -> dict[int, np.ndarray]:
    """``endpoints_by_type``'s dict from the scenes' [type, x, y] rows."""
    out: dict[int, list] = {int(t): [] for t in GOAL_TYPES}
    for rows in per_scene:
        for kind, x, y in rows:
            out[int(kind)].append((x, y))
    return {k: np.array(v, np.float64).reshape(-1, 2) for k, v in out.items()}


def _fill(caches: list[SampleCache], scenario) -> list[Entry]:
    """Fill every cache with ``scenario``'s samples; returns each cache's entry."""
    shared: dict = {}                       # the scene's map, LiDAR and agent polylines
    return [cache.entry(scenario, shared) for cache in caches]


class _CachePool:
    """Worker processes that fill ``SampleCache``s, with at most two scenes per worker in
    flight (memory holds a few scenes, not the split) and results in submission order."""

    def __init__(self, caches: list[SampleCache], workers: int):
        import multiprocessing

        # spawn: a fresh interpreter per worker (forking a process that already runs torch's
        # thread pools can deadlock); each loads the LiDAR extractor once.
        context = multiprocessing.get_context("spawn")
        self.pool = context.Pool(workers, initializer=_cache_worker_start,
                                 initargs=(os.getpid(),
                                           [(c.directory.parent, c.config) for c in caches]))
        self.pending: collections.deque = collections.deque()
        self.window = 2 * workers

    def submit(self, scenario) -> list[list[Entry]]:
        """Queue ``scenario``; returns the entries finished meanwhile (in order)."""
        self.pending.append(self.pool.apply_async(_cache_worker_entry, (scenario,)))
        done = []
        while len(self.pending) >= self.window:
            done.append(self.pending.popleft().get())
        return done

    def drain(self) -> list[list[Entry]]:
        done = [result.get() for result in self.pending]
        self.pending.clear()
        return done

    def close(self) -> None:
        self.pool.terminate()
        self.pool.join()


_WORKER_CACHES: list[SampleCache] = []      # per preprocessing worker process


def _cache_worker_start(parent: int, roots_and_configs) -> None:
    exit_with_parent(parent)                  # a killed run leaves no worker behind
    torch.set_num_threads(1)                  # the workers share the cores
    _WORKER_CACHES[:] = [SampleCache(root, config) for root, config in roots_and_configs]


def _cache_worker_entry(scenario) -> list[Entry]:
    return _fill(_WORKER_CACHES, scenario)


def goals_from(config: MGTRConfig, endpoints, say=tqdm.write) -> np.ndarray:
    """K-means goals of the training endpoints; ``say`` tells what was filled in."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        goals = compute_goals(endpoints, config.decoder.num_goals, config.train.seed)
    for w in caught:
        say(f"goals: {w.message}")
    return goals


def epoch_batches(config: MGTRConfig, n: int, epoch: int) -> list[np.ndarray]:
    """The sample indices of every batch of ``epoch``: a permutation drawn from the seed and
    the epoch alone, so that a resumed run sees the same order without saved sampler state."""
    order = np.random.default_rng([config.train.seed, epoch]).permutation(n)
    size = config.train.batch_size
    return [order[i: i + size] for i in range(0, n, size)]
