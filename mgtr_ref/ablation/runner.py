"""``run_ablation``: train and score every Table III row for every seed, resumably, several
runs side by side.

The output folder holds::

    OUT/protocol.json            the protocol (all runs of OUT share it; seeds may be added,
                                 and every seed scored in OUT is summarised)
    OUT/data/                    the simulated scenes, unless --data names a folder
    OUT/cache/                   one sample cache for every run (keyed by content and inputs)
    OUT/runs/<row>-seed<S>/      a ``mgtr-ref train`` run directory, with its
                                 test_predictions.npz and test_metrics.json
    OUT/runs/constant_velocity/  the baseline's test_predictions.npz and test_metrics.json
    OUT/logs/<row>-seed<S>.log   each training's output (runs side by side, or progress=False)
    OUT/timings.jsonl            wall time of every step, over all sessions
    OUT/results.json, results.md, ablation.png, learning_curves.png
                                 (``mgtr_ref.ablation.results``)

Each step is skipped when its output is there, so the command resumes after any stop: a run
with a finished ``last.pt`` is not trained again, an unfinished one continues from it
(``train --resume``: bit-identical to an uninterrupted run on the CPU), a run folder that a
kill left without a checkpoint starts again, and a scored run is not scored again.

**Runs side by side.** Each training is a child process (``python -m mgtr_ref.cli train``, or
``torchrun`` with ``nproc`` > 1) with the protocol's ``threads`` torch threads (1), which
also scores its last checkpoint on the test split (``train --test``); ``parallel`` of them run
at once. ``"auto"`` runs ``cores // threads`` at once on the CPU (one at a time on a GPU or
under torchrun): two 1-thread runs on 2 cores finish more steps per hour than one 2-thread
run (``benchmarks/ablation_speed.py``). A run's weights and scores do not depend on the
schedule: its thread count is fixed, its kernels are deterministic, and every run reads the
same cache (tested: side by side and one by one give equal weights, bit for bit). One progress
line follows every run's epochs; each child's output goes to ``OUT/logs``.

Taught in notebook 11 (``notebooks/11_ablation.ipynb``).

Deviations from the paper: see ``mgtr_ref.ablation.protocol``.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from mgtr_ref.ablation.protocol import ABLATION_ROWS, BEFORE_FIELD, Protocol
from mgtr_ref.ablation.records import first_scenarios, record_timing, run_name
from mgtr_ref.io.atomic import locked_folder
from mgtr_ref.utils import atomic_file

BASELINE = "constant_velocity"
SPLITS = ("train", "test", "val")
CHECKPOINT_EVERY = 100   # steps: a stopped run loses at most this many (~40 s of `small`)


def _write_json(path: Path, value) -> None:
    with atomic_file(path) as fh:
        fh.write((json.dumps(value, indent=1, allow_nan=False) + "\n").encode())


class TrainingFailed(ValueError):
    """A training of the ablation exited with an error: said in one line (its command and
    where its output went), as the command line says a user's mistake."""


def check_protocol(out: Path, protocol: Protocol) -> None:
    """Record the protocol in ``out``, or refuse one that differs from the recorded one."""
    path = out / "protocol.json"
    if path.exists():
        recorded = {**BEFORE_FIELD, **json.loads(path.read_text())}
        wanted = json.loads(json.dumps(protocol.fixed()))
        changed = sorted(k for k in set(recorded) | set(wanted)
                         if recorded.get(k) != wanted.get(k))
        if changed:
            k = changed[0]
            if k not in recorded:
                raise ValueError(f"{path}: this folder's runs were made by an earlier version "
                                 f"of the runner, which did not fix {k} (now {wanted[k]!r}); "
                                 f"new runs would not be comparable with them: use another "
                                 f"--out")
            raise ValueError(f"{path}: this folder holds protocol runs with {k} = "
                             f"{recorded.get(k)!r}, not {wanted.get(k)!r}; use another --out")
        return
    out.mkdir(parents=True, exist_ok=True)
    _write_json(path, protocol.fixed())


def split_files(data: Path, split: str) -> list[Path]:
    """The split's TFRecord shards in ``data`` (as ``simulate`` names them; no dotfiles or
    ``*.part``)."""
    return sorted(p for p in data.glob(f"{split}.tfrecord-*")
                  if not p.name.startswith(".") and not p.name.endswith(".part"))


def _splits(protocol: Protocol) -> dict[str, int]:
    """The splits a protocol reads and how many scenes of each (no ``val`` without
    validation scenes)."""
    scenes = {"train": protocol.train_scenes, "test": protocol.test_scenes,
              "val": protocol.val_scenes}
    return {split: scenes[split] for split in SPLITS if scenes[split]}


def ensure_data(protocol: Protocol, data: Path | None, out: Path, workers: int,
                say=print) -> Path:
    """The folder with the protocol's splits: ``data`` as given (it must hold them), or
    ``out/data``, simulated there if a split is missing or too small."""
    from mgtr_ref.town.simulate import simulate

    if data is not None:
        for split in _splits(protocol):
            if not split_files(data, split):
                raise ValueError(f"--data {data}: no {split}.tfrecord-* shards (make them "
                                 f"with: mgtr-ref simulate --preset laptop --out {data})"
                                 + ("; --val-scenes 0 runs without learning curves"
                                    if split == "val" else ""))
        return data
    data = out / "data"
    for split, scenes in _splits(protocol).items():
        manifest = data / f"manifest_{split}.json"
        if manifest.exists():
            made = json.loads(manifest.read_text())
            if made.get("scenes", 0) >= scenes and made.get("seed") == protocol.data_seed:
                continue
        say(f"simulating {scenes} {split} scenes into {data} (seed {protocol.data_seed})")
        tic = time.perf_counter()
        simulate(data, scenes, protocol.data_seed, split, max(1, workers))
        record_timing(out, f"simulate {split}", time.perf_counter() - tic)
    return data


def _preprocess(protocol: Protocol, rows, data: Path, cache: Path, workers: int,
                out: Path, say, progress: bool = True) -> None:
    """Fill the cache for every row's inputs (rows that share inputs share entries), in
    ``workers`` processes, before any training: one pass over each split fills every row's
    entries (``prepare(also=...)``); the trainings then read them with none."""
    from mgtr_ref.inputs.sample_cache import SampleCache
    from mgtr_ref.training import prepare

    inputs = list(dict.fromkeys(protocol.config(row, protocol.seeds[0]).inputs for row in rows))
    first, *others = (SampleCache(cache, i) for i in inputs)
    tic = time.perf_counter()
    for split, limit in _splits(protocol).items():
        files = split_files(data, split)
        entries, _, _ = prepare(files, first, progress=progress, also=others,
                                desc=f"{len(inputs)} row input(s) {split}", limit=limit,
                                workers=workers)
        if len(entries) < limit:
            raise ValueError(f"{files[0].parent}: {len(entries)} {split} scene(s), the "
                             f"protocol needs {limit}")
    seconds = time.perf_counter() - tic
    if seconds > 5:
        say(f"preprocessed the inputs of {len(inputs)} row(s) in {seconds / 60:.1f} min")
        record_timing(out, "preprocess", seconds)


def _train_command(protocol: Protocol, row: str, seed: int, train_files, run_dir: Path,
                   cache: Path, device: str, nproc: int, mode: str, test_files=(),
                   threads: int | None = None, sample_memory: int | None = None,
                   val_files=()) -> list[str]:
    head = ([sys.executable, "-m", "torch.distributed.run", f"--nproc_per_node={nproc}",
             "-m", "mgtr_ref.cli"] if nproc > 1 else [sys.executable, "-m", "mgtr_ref.cli"])
    command = [*head, "train", "--preset", protocol.preset, "--ablation", row,
               "--seed", str(seed), "--epochs", str(protocol.epochs),
               "--scenes", str(protocol.train_scenes), "--precision", protocol.precision,
               "--device", device, "--cache", str(cache), "--out", str(run_dir),
               "--checkpoint-every", str(CHECKPOINT_EVERY), "--data", *map(str, train_files)]
    if test_files:
        command += ["--test", *map(str, test_files), "--test-scenes", str(protocol.test_scenes)]
    if val_files:
        command += ["--val", *map(str, val_files), "--val-scenes", str(protocol.val_scenes)]
    if threads:
        command += ["--threads", str(threads)]
    if protocol.decay_start_epoch is not None:
        command += ["--decay-start-epoch", str(protocol.decay_start_epoch)]
    if sample_memory is not None:                   # bytes -> the flag's MiB
        command += ["--sample-memory", str(sample_memory >> 20)]
    return command + ([f"--{mode}"] if mode else [])


def _train_mode(run_dir: Path) -> str:
    """How to continue a run folder: "done", "resume", "overwrite" (a folder a kill left
    without a checkpoint) or "" (a fresh folder)."""
    from mgtr_ref.training import load_checkpoint

    last = run_dir / "last.pt"
    if last.exists():
        info = load_checkpoint(last).checkpoint_info
        return "done" if info["finished"] else "resume"
    held = [p for p in run_dir.iterdir()] if run_dir.is_dir() else []
    return "overwrite" if held else ""


def _scored(run_dir: Path) -> bool:
    """Scored after its last checkpoint was written."""
    metrics, last = run_dir / "test_metrics.json", run_dir / "last.pt"
    return metrics.exists() and (not last.exists()
                                 or metrics.stat().st_mtime >= last.stat().st_mtime)


def side_by_side(parallel, device: str, nproc: int, runs: int, threads: int = 1) -> int:
    """How many runs train at once: ``parallel`` as given (an int), or for ``"auto"`` as many
    as the cores hold at ``threads`` each on the CPU, and one on a GPU or under torchrun;
    never more than the runs to train."""
    from mgtr_ref.runtime import available_cores

    if parallel == "auto":
        parallel = (1 if nproc > 1 or not device.startswith("cpu")
                    else available_cores() // threads)
    return max(1, min(int(parallel), runs))


class _Trainings:
    """The child processes of the runs being trained, at most ``slots`` at once, with one
    progress line over all their epochs (from each run's ``metrics.jsonl``)."""

    def __init__(self, out: Path, slots: int, threads: int, epochs: int, total: int,
                 say, progress: bool):
        from tqdm import tqdm

        self.out, self.slots, self.threads, self.say = out, slots, threads, say
        self.epochs = epochs
        self.running: dict[str, tuple[subprocess.Popen, float, object, str]] = {}
        self.passthrough = progress and slots == 1        # the child's own bars show
        self.bar = tqdm(total=total, unit="epoch", desc="training", leave=False,
                        disable=not progress or self.passthrough)
        self.failed: list[str] = []
        self.epochs_seen: dict[str, list[int]] = {}      # run -> [at its start, now]

    def free_slot(self) -> bool:
        """Wait until a training may start; False once one has failed (the running ones
        finish, no new one starts)."""
        while len(self.running) >= self.slots and not self.failed:
            self.wait_one()
        return not self.failed

    def start(self, name: str, command: list[str]) -> None:
        """Start one training in a free slot (``free_slot`` first)."""
        assert len(self.running) < self.slots, "no free slot"
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": str(self.threads),
               "MKL_NUM_THREADS": str(self.threads)}          # NumPy's threads as torch's
        log = None
        if not self.passthrough:
            (self.out / "logs").mkdir(exist_ok=True)
            log = open(self.out / "logs" / f"{name}.log", "ab")
        child = subprocess.Popen(command, env=env, stdout=log,
                                 stderr=subprocess.STDOUT if log else None)
        self.running[name] = (child, time.perf_counter(), log, " ".join(command))
        start = _epochs_done(self.out / "runs" / name)
        self.epochs_seen[name] = [start, start]

    def wait_one(self) -> None:
        """Wait until a running training ends; record its time, or its failure."""
        while True:
            for name, (child, tic, log, command) in list(self.running.items()):
                if child.poll() is None:
                    continue
                del self.running[name]
                if log is not None:
                    log.close()
                if child.returncode:
                    where = "" if self.passthrough else f" (its output: {log.name})"
                    self.failed.append(f"training {name} failed (exit {child.returncode})"
                                       f"{where}: {command}")
                    self.say(self.failed[-1])
                else:
                    seconds = time.perf_counter() - tic
                    record_timing(self.out, f"train {name}", seconds, parallel=self.slots,
                                  threads=self.threads)
                    self.epochs_seen[name][1] = self.epochs
                self._show()
                return
            self._show()
            time.sleep(0.5)

    def _show(self) -> None:
        """The progress line: epochs done over all runs, and each running run's epoch."""
        if self.bar.disable:
            return
        for name in self.running:
            self.epochs_seen[name][1] = _epochs_done(self.out / "runs" / name)
        self.bar.set_postfix_str(", ".join(f"{name} {self.epochs_seen[name][1]}/{self.epochs}"
                                           for name in self.running))
        gone = sum(now - start for start, now in self.epochs_seen.values())
        self.bar.update(max(0, gone - self.bar.n))

    def finish(self) -> None:
        while self.running:
            self.wait_one()
        self.bar.close()

    def stop(self) -> None:
        """Stop every running training (an error or an interrupt here): each resumes from
        its last checkpoint next time."""
        for child, *_ in self.running.values():
            child.terminate()
        for child, _, log, _ in self.running.values():
            child.wait()
            if log is not None:
                log.close()
        self.running.clear()
        self.bar.close()


def _epochs_done(run_dir: Path) -> int:
    """Epochs a run has logged in ``metrics.jsonl`` (0 before its first)."""
    try:
        lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    except OSError:
        return 0
    for line in reversed(lines):
        try:
            return int(json.loads(line)["epoch"])
        except (ValueError, KeyError, TypeError):
            continue
    return 0


def _train_all(protocol: Protocol, rows, out: Path, data: Path, cache: Path,
               device: str, nproc: int, parallel, say, progress: bool) -> None:
    """Train (and score) every run of the protocol not yet finished, ``parallel`` at once."""
    from mgtr_ref.runtime import available_cores
    from mgtr_ref.training.data import sample_memory

    train_files, test_files = split_files(data, "train"), split_files(data, "test")
    val_files = split_files(data, "val") if protocol.val_scenes else []
    runs = [(row, seed) for seed in protocol.seeds for row in rows]
    todo = []
    for n, (row, seed) in enumerate(runs, 1):
        mode = _train_mode(out / "runs" / run_name(row, seed))
        if mode == "done":
            say(f"[{n}/{len(runs)}] {row}, seed {seed}: trained")
        else:
            todo.append((n, row, seed, mode))
    if not todo:
        return
    threads = protocol.threads
    slots = side_by_side(parallel, device, nproc, len(todo), threads)
    if slots > 1:
        say(f"{len(todo)} run(s) to train, {slots} side by side with {threads} thread(s) each; "
            f"their output: {out / 'logs'}")
    if slots * threads * nproc > available_cores():
        say(f"note: {slots} run(s) x {nproc} process(es) x {threads} thread(s) on "
            f"{available_cores()} core(s): the runs will slow each other")
    left = sum(protocol.epochs - _epochs_done(out / "runs" / run_name(r, s)) * (m == "resume")
               for _, r, s, m in todo)
    trainings = _Trainings(out, slots, threads, protocol.epochs, left, say, progress)
    try:
        for n, row, seed, mode in todo:
            run_dir = out / "runs" / run_name(row, seed)
            if not trainings.free_slot():
                break                                    # one failed: start no more
            say(f"[{n}/{len(runs)}] {row}, seed {seed}: "
                f"{'resuming' if mode == 'resume' else 'training'}")
            if mode == "overwrite":
                shutil.rmtree(run_dir)
            trainings.start(run_name(row, seed), _train_command(
                protocol, row, seed, train_files, run_dir, cache, device, nproc,
                "resume" if mode == "resume" else "", test_files, threads,
                sample_memory(slots * nproc), val_files))
        trainings.finish()
    except BaseException:
        trainings.stop()
        raise
    if trainings.failed:
        raise TrainingFailed("; ".join(trainings.failed) + "; the runs that finished are kept, "
                             "and the same command resumes the rest once this is fixed")


def run_ablation(protocol: Protocol, out, data=None, rows=ABLATION_ROWS, device: str = "cpu",
                 nproc: int = 1, workers: int = 2, say=print, command: str | None = None,
                 progress: bool = True, parallel="auto") -> dict:
    """Train, score and summarise every (row, seed) of ``protocol`` into ``out`` (module
    docstring); returns the results (``mgtr_ref.ablation.results.summarise``).
    ``parallel``: runs side by side, an int or ``"auto"`` (``side_by_side``).
    ``progress=False``: no progress line, and each training's output goes to
    ``out/logs/<run>.log`` instead of this process's terminal. One ablation at a time writes
    into ``out`` (``mgtr_ref.io.atomic.locked_folder``)."""
    out = Path(out)
    with locked_folder(out, "mgtr-ref ablation"):
        check_protocol(out, protocol)
        return _run_ablation(protocol, out, data, rows, device, nproc, workers, say, command,
                             progress, parallel)


def _run_ablation(protocol, out: Path, data, rows, device, nproc, workers, say, command,
                  progress, parallel) -> dict:
    """``run_ablation`` once its folder is locked."""
    from mgtr_ref.ablation.results import write_results
    from mgtr_ref.baselines import constant_velocity
    from mgtr_ref.metrics.evaluate import evaluate_predictions
    from mgtr_ref.training import write_scores

    started = time.perf_counter()
    try:
        data = ensure_data(protocol, Path(data) if data is not None else None, out, workers,
                           say)
        test_files = split_files(data, "test")
        cache = out / "cache"
        _preprocess(protocol, rows, data, cache, workers, out, say, progress)
        _train_all(protocol, rows, out, data, cache, device, nproc, parallel, say, progress)
        scenarios = _score_left(protocol, rows, out, test_files, cache, workers, device, say)
        baseline_dir = out / "runs" / BASELINE
        if not _scored(baseline_dir):
            scenarios = scenarios or first_scenarios(test_files, protocol.test_scenes)
            predictions = constant_velocity(scenarios)
            write_scores(baseline_dir, predictions,
                         evaluate_predictions(scenarios, predictions))
    finally:
        record_timing(out, "elapsed", time.perf_counter() - started)
    say(f"runs done in {(time.perf_counter() - started) / 60:.1f} min; summarising")
    seeds = folder_seeds(out, rows, protocol.seeds)
    if seeds != tuple(protocol.seeds):
        earlier = [s for s in seeds if s not in protocol.seeds]
        say(f"summarising seeds {', '.join(map(str, seeds))}: seed(s) "
            f"{', '.join(map(str, earlier))} scored in this folder by an earlier call")
    return write_results(out, protocol.with_overrides(seeds=seeds), rows, test_files,
                         scenarios, say, command)


def folder_seeds(out: Path, rows, seeds) -> tuple[int, ...]:
    """``seeds`` and every other seed whose runs of all ``rows`` are scored in ``out`` (the
    folder's protocol is fixed, its seeds may be added: seeds run into one folder by separate
    calls are summarised together), in increasing order."""
    found = set(seeds)
    for path in (out / "runs").glob(f"{rows[0]}-seed*"):
        tail = path.name[len(rows[0]) + len("-seed"):]
        if tail.isdigit() and all(_scored(out / "runs" / run_name(row, int(tail)))
                                  for row in rows):
            found.add(int(tail))
    return tuple(sorted(found))


def _score_left(protocol: Protocol, rows, out: Path, test_files, cache: Path, workers: int,
                device: str, say) -> list | None:
    """Score the runs that have no scores of their last checkpoint (trained by an older
    runner, or stopped while scoring), one test set per row; returns the test scenarios if
    it read them."""
    from mgtr_ref.inputs.sample_cache import SampleCache
    from mgtr_ref.training import SampleDataset, prepare, score_run

    scenarios = None
    for row in rows:
        todo = [seed for seed in protocol.seeds
                if not _scored(out / "runs" / run_name(row, seed))]
        if not todo:
            continue
        say(f"scoring {row} on {protocol.test_scenes} test scenes: seeds {todo}")
        tic = time.perf_counter()
        entries, _, scenarios = prepare(test_files, SampleCache(cache, protocol.config(
            row, todo[0]).inputs), limit=protocol.test_scenes, keep=True, workers=workers)
        dataset = SampleDataset(entries)
        samples = [dataset[j] for j in range(len(dataset))]
        for seed in todo:
            score_run(out / "runs" / run_name(row, seed) / "last.pt", samples, scenarios,
                      protocol.precision, device)
        record_timing(out, f"score {row}", time.perf_counter() - tic)
    return scenarios
