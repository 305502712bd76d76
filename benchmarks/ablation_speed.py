"""Table III runs per hour: the ablation runner as it was at a git revision (runs one after
the other, each parsing its scenes and scored afterwards) against this checkout's runner, side
by side in one script, on the same scenes and the same warm sample caches.

    python benchmarks/ablation_speed.py [--baseline REV] [--epochs 8] [--rows ROW ...]
        [--seeds 0] [--schedules baseline serial parallel] [--data DIR] [--out DIR]

Each schedule runs ``mgtr-ref ablation run --protocol quick`` (with ``--epochs`` if given) in a
folder of its own under ``--out``:

* ``baseline``: the package at ``REV`` (a temporary git worktree; default the commit before
  the runs-per-hour work), which trains its runs one after the other;
* ``serial``: this checkout with ``--parallel 1``;
* ``parallel``: this checkout with ``--parallel auto`` (one run per core).

Before the timed command, each folder's cache is filled (``mgtr-ref preprocess``, untimed) so
that every schedule starts warm, as a resumed or repeated ablation does. Printed: each
schedule's wall minutes and its speed-up over the first; then, run by run, whether the final
weights (every tensor of ``last.pt``) and the test metrics (``test_metrics.json``) are equal:
between this checkout's schedules (they must be, bit for bit) and, for information, between
``baseline`` and the first of them (they differ in the last bits: the baseline trained with
every core's threads, the protocol now fixes one). ``--fixed-costs`` also times, on this
checkout, what a run pays besides its steps: finding its samples (warm), the runner's check of
the caches on a resume, and scoring the test scenes, per scene, so that they can be set
against a run's training time (``--cache OUT/parallel/cache`` times a warm cache already
made, and runs no schedule).

Run it alone: another process on the same cores slows every schedule several-fold.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_BASELINE = "387cb3c"     # main before issue 29: serial runner, version 6 cache
ROWS = ("baseline", "multi_granular_map", "multi_granular_lidar", "motion_aware_search")


def _cli(tree: Path, *args: str, log=None) -> float:
    """Run ``python -m mgtr_ref.cli ARGS`` with ``tree``'s package; returns its wall time."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    tic = time.perf_counter()
    subprocess.run([sys.executable, "-m", "mgtr_ref.cli", *args], cwd=tree, env=env,
                   check=True, stdout=log, stderr=subprocess.STDOUT if log else None)
    return time.perf_counter() - tic


def _schedule(name: str, tree: Path, data: Path, out: Path, args) -> float:
    """Warm the schedule's cache, then time its ablation command (minutes)."""
    folder = out / name
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "benchmark.log", "ab") as log:
        for split in ("train", "test"):
            files = sorted(str(p) for p in data.glob(f"{split}.tfrecord-*"))
            _cli(tree, "preprocess", "--preset", "small", "--ablation", *args.rows,
                 "--cache", str(folder / "cache"), "--workers", "2", "--data", *files, log=log)
        command = ["ablation", "run", "--protocol", "quick", "--data", str(data), "--out",
                   str(folder), "--rows", *args.rows, "--seeds", *map(str, args.seeds)]
        if args.epochs:
            command += ["--epochs", str(args.epochs)]
        if "--val-scenes" in (tree / "mgtr_ref" / "ablation" / "cli.py").read_text():
            command += ["--val-scenes", "0"]         # as the runners before learning curves
        if name != "baseline":
            command += ["--parallel", "1" if name == "serial" else "auto"]
        seconds = _cli(tree, *command, log=log)
    return seconds / 60


def _same_runs(first: Path, other: Path, rows, seeds) -> list[tuple[str, bool, bool]]:
    """(run, same weights, same test metrics) of every run of two schedules."""
    import torch

    out = []
    for seed in seeds:
        for row in rows:
            run = f"{row}-seed{seed}"
            a = torch.load(first / "runs" / run / "last.pt", weights_only=True)["state_dict"]
            b = torch.load(other / "runs" / run / "last.pt", weights_only=True)["state_dict"]
            weights = a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
            metrics = [json.loads((f / "runs" / run / "test_metrics.json").read_text())
                       for f in (first, other)]
            out.append((run, weights, metrics[0] == metrics[1]))
    return out


def fixed_costs(data: Path, rows, cache: Path | None = None) -> dict[str, float]:
    """Seconds per scene, on warm caches (``cache``, e.g. a schedule's; else a temporary one
    filled first, untimed), of what a run pays besides its steps."""
    sys.path.insert(0, str(ROOT))
    from mgtr_ref.ablation.protocol import PROTOCOLS
    from mgtr_ref.inputs.sample_cache import SampleCache
    from mgtr_ref.training import SampleDataset, prepare, score_run, train

    quick = PROTOCOLS["quick"]
    train_files = sorted(data.glob("train.tfrecord-*"))
    test_files = sorted(data.glob("test.tfrecord-*"))
    with tempfile.TemporaryDirectory() as tmp:
        caches = [SampleCache(cache or tmp, quick.config(row, 0).inputs) for row in rows]
        for files in (train_files, test_files):                 # fill, untimed
            prepare(files, caches[0], also=caches[1:], workers=2)
        tic = time.perf_counter()
        entries, _, _ = prepare(train_files, caches[0])
        find = (time.perf_counter() - tic) / len(entries)
        tic = time.perf_counter()
        for files in (train_files, test_files):
            prepare(files, caches[0], also=caches[1:])
        check = (time.perf_counter() - tic) / (len(entries) * len(rows))
        config = quick.config(rows[0], 0)
        model_dir = Path(tmp) / "run"
        train(config, train_files, model_dir, epochs=1, progress=False,
              cache_dir=cache or tmp, scenes=16)
        tic = time.perf_counter()
        test, _, scenarios = prepare(test_files, caches[0], keep=True)
        dataset = SampleDataset(test)
        score_run(model_dir / "last.pt", [dataset[j] for j in range(len(dataset))], scenarios)
        score = (time.perf_counter() - tic) / len(scenarios)
    return {"find samples per train scene": find,
            "cache check per train scene and row": check,
            "scoring per test scene": score}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default=DEFAULT_BASELINE, metavar="REV")
    ap.add_argument("--epochs", type=int, help="override the quick protocol's 8 epochs")
    ap.add_argument("--rows", nargs="+", default=list(ROWS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--schedules", nargs="+", default=["baseline", "parallel"],
                    choices=("baseline", "serial", "parallel"))
    ap.add_argument("--data", type=Path, help="folder with the quick protocol's train and "
                    "test shards (default: simulated into --out/data)")
    ap.add_argument("--out", type=Path, help="working folder (default: a temporary one)")
    ap.add_argument("--fixed-costs", action="store_true")
    ap.add_argument("--cache", type=Path, help="--fixed-costs: a warm cache to time (e.g. "
                    "OUT/parallel/cache of an earlier call)")
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="ablation_speed_"))
    data = args.data or out / "data"
    if not args.data:
        for split, scenes in (("train", 400), ("test", 100)):
            _cli(ROOT, "simulate", "--scenes", str(scenes), "--split", split, "--seed", "0",
                 "--workers", "2", "--out", str(data))
    minutes, tree = {}, None
    args.schedules = [] if args.fixed_costs and args.cache else args.schedules
    try:
        for name in args.schedules:
            if name == "baseline":
                tree = out / "baseline-tree"
                subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q",
                                str(tree), args.baseline], check=True)
            minutes[name] = _schedule(name, tree if name == "baseline" else ROOT, data, out,
                                      args)
            print(f"{name}: {minutes[name]:.1f} min", flush=True)
    finally:
        if tree is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(tree)], check=False)
    first = args.schedules[0] if args.schedules else None
    runs = len(args.rows) * len(args.seeds)
    if first:
        print(f"\n{runs} run(s) of the quick protocol ({args.epochs or 8} epochs), "
              f"{os.cpu_count()} cores, warm caches:")
    for name, value in minutes.items():
        print(f"  {name:<10}{value:>7.1f} min   {minutes[first] / value:>5.2f}x {first}")
    ours = [name for name in args.schedules if name != "baseline"]
    pairs = [(ours[0], name) for name in ours[1:]]          # the identity the runner promises
    if "baseline" in args.schedules and ours:               # for information: other threads
        pairs.append(("baseline", ours[0]))
    for a, b in pairs:
        for run, weights, metrics in _same_runs(out / a, out / b, args.rows, args.seeds):
            print(f"  {b} vs {a}, {run}: weights {'equal' if weights else 'differ'}, "
                  f"test metrics {'equal' if metrics else 'differ'}")
    if args.fixed_costs:
        for what, seconds in fixed_costs(data, args.rows, args.cache).items():
            print(f"  {what}: {seconds * 1000:.1f} ms")


if __name__ == "__main__":
    main()
