"""``run_ablation``: train and score every Table III row for every seed, resumably.

The output folder holds::

    OUT/protocol.json            the protocol (all runs of OUT share it; seeds may be added)
    OUT/data/                    the simulated scenes, unless --data names a folder
    OUT/cache/                   one sample cache for every run (keyed by content and inputs)
    OUT/runs/<row>-seed<S>/      a ``mgtr-ref train`` run directory, plus
                                 test_predictions.npz and test_metrics.json once scored
    OUT/runs/constant_velocity/  the baseline's test_predictions.npz and test_metrics.json
    OUT/logs/<row>-seed<S>.log   each training's output (with ``progress=False`` only)
    OUT/timings.jsonl            wall time of every step, over all sessions
    OUT/results.json, results.md, ablation.png      (``mgtr_ref.ablation.results``)

Each step is skipped when its output is there, so the command resumes after any stop: a run
with a finished ``last.pt`` is not trained again, an unfinished one continues from it
(``train --resume``: bit-identical to an uninterrupted run on the CPU), a run folder that a
kill left without a checkpoint starts again, and a scored run is not scored again. Training
runs in a child process (``python -m mgtr_ref.cli train``, or ``torchrun`` with ``nproc`` > 1),
whose progress bars pass through; the runner prints a line per run with the time left.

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

from mgtr_ref.ablation.protocol import ABLATION_ROWS, Protocol
from mgtr_ref.utils import atomic_file

BASELINE = "constant_velocity"
SPLITS = ("train", "test")
CHECKPOINT_EVERY = 100   # steps: a stopped run loses at most this many (~40 s of `small`)


def record_timing(out: Path, step: str, seconds: float) -> None:
    """Append one step's wall time and the package's git commit to ``out/timings.jsonl``
    (summed over sessions; the results list every commit that did a step)."""
    from mgtr_ref.ablation.results import git_commit

    with open(out / "timings.jsonl", "a") as fh:
        fh.write(json.dumps({"step": step, "seconds": round(seconds, 1),
                             "git_commit": git_commit()}) + "\n")


def timing_records(out: Path) -> list[tuple[str, float, str | None]]:
    """(step, seconds, git commit) of every step recorded in ``out/timings.jsonl``, in order
    (a torn or malformed line skipped; no file: none)."""
    path, records = Path(out) / "timings.jsonl", []
    for line in path.read_text().splitlines() if path.exists() else []:
        try:
            record = json.loads(line)
            records.append((str(record["step"]), float(record["seconds"]),
                            record.get("git_commit")))
        except (ValueError, KeyError, TypeError, AttributeError):
            continue
    return records


def read_timings(out: Path) -> tuple[float, list[str]]:
    """Seconds of every step recorded in ``out/timings.jsonl`` and the git commits that did
    them."""
    records = timing_records(out)
    commits = list(dict.fromkeys(commit for _, _, commit in records if commit))
    return sum(seconds for _, seconds, _ in records), commits


def run_name(row: str, seed: int) -> str:
    return f"{row}-seed{seed}"


def _write_json(path: Path, value) -> None:
    with atomic_file(path) as fh:
        fh.write((json.dumps(value, indent=1, allow_nan=False) + "\n").encode())


def check_protocol(out: Path, protocol: Protocol) -> None:
    """Record the protocol in ``out``, or refuse one that differs from the recorded one."""
    path = out / "protocol.json"
    if path.exists():
        recorded = json.loads(path.read_text())
        wanted = json.loads(json.dumps(protocol.fixed()))
        changed = sorted(k for k in set(recorded) | set(wanted)
                         if recorded.get(k) != wanted.get(k))
        if changed:
            k = changed[0]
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


def ensure_data(protocol: Protocol, data: Path | None, out: Path, workers: int,
                say=print) -> Path:
    """The folder with the protocol's splits: ``data`` as given (it must hold them), or
    ``out/data``, simulated there if a split is missing or too small."""
    from mgtr_ref.town.simulate import simulate

    if data is not None:
        for split in SPLITS:
            if not split_files(data, split):
                raise ValueError(f"--data {data}: no {split}.tfrecord-* shards (make them "
                                 f"with: mgtr-ref simulate --preset laptop --out {data})")
        return data
    data = out / "data"
    for split, scenes in (("train", protocol.train_scenes), ("test", protocol.test_scenes)):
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


def _preprocess(protocol: Protocol, rows, train_files, test_files, cache: Path, workers: int,
                out: Path, say, progress: bool = True) -> None:
    """Fill the cache for every row's inputs (rows that share inputs share entries), in
    ``workers`` processes, before any training: one pass over each split fills every row's
    entries (``prepare(also=...)``); the trainings then read them with none."""
    from mgtr_ref.inputs.sample import SampleCache
    from mgtr_ref.training import prepare

    inputs = list(dict.fromkeys(protocol.config(row, protocol.seeds[0]).inputs for row in rows))
    first, *others = (SampleCache(cache, i) for i in inputs)
    tic = time.perf_counter()
    for files, limit, split in ((train_files, protocol.train_scenes, "train"),
                                (test_files, protocol.test_scenes, "test")):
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
                   cache: Path, device: str, nproc: int, mode: str) -> list[str]:
    head = ([sys.executable, "-m", "torch.distributed.run", f"--nproc_per_node={nproc}",
             "-m", "mgtr_ref.cli"] if nproc > 1 else [sys.executable, "-m", "mgtr_ref.cli"])
    command = [*head, "train", "--preset", protocol.preset, "--ablation", row,
               "--seed", str(seed), "--epochs", str(protocol.epochs),
               "--scenes", str(protocol.train_scenes), "--precision", protocol.precision,
               "--device", device, "--cache", str(cache), "--out", str(run_dir),
               "--checkpoint-every", str(CHECKPOINT_EVERY), "--data", *map(str, train_files)]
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


def _score(run_dir: Path, samples, scenarios, precision: str, device: str) -> None:
    """Predict the test scenes with the run's last.pt and write its test files."""
    from mgtr_ref.metrics.evaluate import evaluate_predictions
    from mgtr_ref.training import load_checkpoint, predict_samples

    model = load_checkpoint(run_dir / "last.pt", device)
    predictions = predict_samples(model, samples, precision=precision)
    _write_scores(run_dir, predictions, evaluate_predictions(scenarios, predictions))


def _write_scores(run_dir: Path, predictions, metrics) -> None:
    from mgtr_ref.metrics.config import METRICS

    run_dir.mkdir(parents=True, exist_ok=True)
    predictions.save(run_dir / "test_predictions.npz")
    _write_json(run_dir / "test_metrics.json",
                {"average": {m: metrics.average(m) for m in METRICS},
                 "by_type_and_horizon": metrics.official_dict(),
                 "num_groups": [int(n) for n in metrics.num_groups]})


def _scored(run_dir: Path) -> bool:
    """Scored after its last checkpoint was written."""
    metrics, last = run_dir / "test_metrics.json", run_dir / "last.pt"
    return metrics.exists() and (not last.exists()
                                 or metrics.stat().st_mtime >= last.stat().st_mtime)


def run_ablation(protocol: Protocol, out, data=None, rows=ABLATION_ROWS, device: str = "cpu",
                 nproc: int = 1, workers: int = 2, say=print, command: str | None = None,
                 progress: bool = True) -> dict:
    """Train, score and summarise every (row, seed) of ``protocol`` into ``out`` (module
    docstring); returns the results (``mgtr_ref.ablation.results.summarise``).
    ``progress=False``: no progress bars, and each training's output goes to
    ``out/logs/<run>.log`` instead of this process's terminal."""
    from mgtr_ref.ablation.results import write_results
    from mgtr_ref.baselines import constant_velocity
    from mgtr_ref.inputs.sample import SampleCache
    from mgtr_ref.metrics.evaluate import evaluate_predictions
    from mgtr_ref.training import prepare

    out = Path(out)
    check_protocol(out, protocol)
    started = time.perf_counter()
    data = ensure_data(protocol, Path(data) if data is not None else None, out, workers, say)
    train_files, test_files = split_files(data, "train"), split_files(data, "test")
    cache = out / "cache"
    _preprocess(protocol, rows, train_files, test_files, cache, workers, out, say, progress)
    runs = [(row, seed) for seed in protocol.seeds for row in rows]
    durations: list[float] = []
    for n, (row, seed) in enumerate(runs, 1):
        run_dir = out / "runs" / run_name(row, seed)
        mode = _train_mode(run_dir)
        left = len(runs) - n + 1
        minutes = sum(durations) / len(durations) * left / 60 if durations else 0.0
        eta = f", about {minutes:.0f} min left" if minutes >= 1 else ""
        if mode == "done":
            say(f"[{n}/{len(runs)}] {row}, seed {seed}: trained")
            continue
        say(f"[{n}/{len(runs)}] {row}, seed {seed}: "
            f"{'resuming' if mode == 'resume' else 'training'}{eta}")
        if mode == "overwrite":
            shutil.rmtree(run_dir)
            mode = ""
        tic = time.perf_counter()
        train = _train_command(protocol, row, seed, train_files, run_dir, cache, device,
                               nproc, mode)          # not ``command``: the summary's
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        if progress:
            done = subprocess.run(train, env=env)
        else:
            log = out / "logs" / f"{run_name(row, seed)}.log"
            log.parent.mkdir(exist_ok=True)
            with open(log, "ab") as fh:
                done = subprocess.run(train, env=env, stdout=fh, stderr=subprocess.STDOUT)
        if done.returncode:
            where = "" if progress else f" (its output: {out / 'logs'})"
            raise RuntimeError(f"training {run_name(row, seed)} failed (exit "
                               f"{done.returncode}){where}: {' '.join(train)}")
        durations.append(time.perf_counter() - tic)
        record_timing(out, f"train {run_name(row, seed)}", durations[-1])
    scenarios = None                                     # the test scenes, read once
    for row in rows:                                     # score, one test set per row
        todo = [seed for seed in protocol.seeds
                if not _scored(out / "runs" / run_name(row, seed))]
        if not todo:
            continue
        say(f"scoring {row} on {protocol.test_scenes} test scenes: seeds {todo}")
        tic = time.perf_counter()
        entries, _, scenarios = prepare(test_files, SampleCache(cache, protocol.config(
            row, todo[0]).inputs), limit=protocol.test_scenes, keep=True, workers=workers)
        samples = [SampleCache.load(path, i) for path, count in entries for i in range(count)]
        for seed in todo:
            _score(out / "runs" / run_name(row, seed), samples, scenarios,
                   protocol.precision, device)
        record_timing(out, f"score {row}", time.perf_counter() - tic)
    baseline_dir = out / "runs" / BASELINE
    if not _scored(baseline_dir):
        scenarios = scenarios or first_scenarios(test_files, protocol.test_scenes)
        predictions = constant_velocity(scenarios)
        _write_scores(baseline_dir, predictions, evaluate_predictions(scenarios, predictions))
    say(f"runs done in {(time.perf_counter() - started) / 60:.1f} min; summarising")
    return write_results(out, protocol, rows, test_files, scenarios, say, command)


def first_scenarios(files, count: int) -> list:
    """The first ``count`` scenarios of ``files``, in order."""
    from mgtr_ref.io import iter_scenarios

    out = []
    for f in files:
        for scenario in iter_scenarios(f):
            if len(out) == count:
                return out
            out.append(scenario)
    return out
