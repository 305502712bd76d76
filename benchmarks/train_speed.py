"""Training throughput of the MGTR presets: samples/s, GFLOP per sample, and the share of the
CPU's (or GPU's) matrix-multiply rate that a training step reaches, measured in one run.

    python benchmarks/train_speed.py [--presets tiny laptop paper] [--precisions fp32 bf16]
                                     [--steps 5] [--reference] [--baseline REV] [--device cpu]

For each preset and precision, batches of the preset's batch size are drawn from the sample
town's scenes (with LiDAR), a new one each step as in training, and ``--steps`` AdamW steps
(after 2 warm-up steps) are timed, forward + backward + optimiser, with
the determinism ``train`` runs with; the median step is reported.
(GFLOP per sample are counted on the first batch.) Printed per row:

* ``samples/s`` and ``s/step``;
* ``GFLOP/sample``: matrix-multiply FLOPs of forward + backward per sample, counted by
  ``torch.utils.flop_counter`` on the **reference** path (the useful work, the same for every
  implementation of the same function);
* ``GFLOP/s`` achieved, and ``of mm``: that rate over the rate of a 2048 x 2048 matrix product
  of the same precision, measured in the same run.

``--reference`` adds rows for the kept reference paths (``PolylineEncoder.reference`` in place of
its packed forward, ``LocalAttentionLayer._attend_gathered`` in place of the fused kernel and
the scores picked from one product, ``nn.Dropout`` in place of ``mgtr_ref.model.dropout``,
AdamW's loop over parameters in place of its fused kernel), so a speed-up is a ratio measured
side by side. ``--baseline REV`` adds rows
for the package as it was at git revision ``REV`` (checked out in a temporary worktree and run
in a subprocess right after, on the same machine): the speed-up against an earlier version.
Run it alone: another process on the same cores slows every row several-fold.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from contextlib import ExitStack, nullcontext
from pathlib import Path
from unittest import mock

from train_setup import TrainingBench, train_determinism
from worktree import add_revision_arguments, enter_package_root, run_at_revision

ROOT = Path(__file__).resolve().parents[1]
TOWN = ROOT / "data_samples" / "town" / "samples.tfrecord-00000-of-00001"


def matmul_rate(dtype, device: str, size: int = 2048, repeat: int = 5) -> float:
    """FLOP/s of a size x size matrix product in ``dtype`` (best of ``repeat``)."""
    import torch

    a = torch.randn(size, size, device=device).to(dtype)
    b = torch.randn(size, size, device=device).to(dtype)
    best = float("inf")
    for _ in range(repeat + 1):
        if device == "cuda":
            torch.cuda.synchronize()
        t = time.perf_counter()
        a @ b
        if device == "cuda":
            torch.cuda.synchronize()
        best = min(best, time.perf_counter() - t)
    return 2 * size ** 3 / best


def _reference_paths():
    """Patch the fast paths back to their kept references (``--reference`` rows): the plain
    polyline encoder, the local attention that gathers keys per neighbourhood, and
    ``nn.Dropout``'s mask. A revision from before a fast path has nothing to patch there."""
    import torch

    stack = ExitStack()
    try:
        from mgtr_ref.model.polyline_encoder import PolylineEncoder
        if hasattr(PolylineEncoder, "reference"):
            stack.enter_context(mock.patch.object(PolylineEncoder, "forward",
                                                  PolylineEncoder.reference))
        from mgtr_ref.model.local_attention import LocalAttentionLayer
        if hasattr(LocalAttentionLayer, "_attend_gathered"):
            stack.enter_context(mock.patch.object(LocalAttentionLayer, "_attend",
                                                  LocalAttentionLayer._attend_gathered))
        if hasattr(LocalAttentionLayer, "_masked_form"):
            stack.enter_context(mock.patch.object(LocalAttentionLayer, "_masked_form",
                                                  lambda self, n, k: False))
        from mgtr_ref.model.dropout import Dropout

        def plain_dropout(self, x):
            return torch.nn.functional.dropout(x, self.p, self.training)
        stack.enter_context(mock.patch.object(Dropout, "forward", plain_dropout))
    except ImportError:                       # an older revision: no mgtr_ref.model.dropout
        pass
    return stack


def measure(preset: str, precision: str, steps: int, device: str, reference: bool) -> dict:
    """One row: time ``steps`` training steps of ``preset`` (module docstring)."""
    import numpy as np
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    bench = TrainingBench(TOWN, preset, precision, device, plain_adamw=reference)
    draw = np.random.default_rng(0)         # a new batch each step, as training has
    batches = [bench.batch(draw) for _ in range(steps + 3)]
    size = bench.cfg.train.batch_size
    with train_determinism():                                         # as train() runs
        with _reference_paths():  # the useful FLOPs: counted once, on the reference path
            counter = FlopCounterMode(display=False)
            with counter:
                bench.step(batches[0])
        with _reference_paths() if reference else nullcontext():
            for batch in batches[1:3]:
                bench.step(batch)
            times = []
            for batch in batches[3:]:
                t = time.perf_counter()
                bench.step(batch)
                times.append(time.perf_counter() - t)
    seconds = statistics.median(times)
    flops = counter.get_total_flops() / size
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    return {"preset": preset, "precision": precision, "path": "reference" if reference else
            "fast", "batch": size, "s_per_step": seconds, "samples_per_s": size / seconds,
            "gflop_per_sample": flops / 1e9, "gflop_per_s": flops * size / seconds / 1e9,
            "mm_gflop_per_s": matmul_rate(dtype, device) / 1e9}


def _print(row: dict, label: str) -> None:
    if "error" in row:
        print(f"{label:<10}{row['preset']:>7} {row['precision']:>5} {row['path']:>9}  "
              f"does not run: {row['error']}", flush=True)
        return
    print(f"{label:<10}{row['preset']:>7} {row['precision']:>5} {row['path']:>9}  "
          f"{row['samples_per_s']:7.1f} samples/s {row['s_per_step']:7.3f} s/step  "
          f"{row['gflop_per_sample']:6.2f} GFLOP/sample {row['gflop_per_s']:7.1f} GFLOP/s  "
          f"of mm {row['gflop_per_s'] / row['mm_gflop_per_s']:.2f} "
          f"(mm {row['mm_gflop_per_s']:.0f} GFLOP/s)", flush=True)


def _baseline(rev: str, args) -> list[dict]:
    """The same rows for the package at git revision ``rev`` (its own worktree)."""
    return run_at_revision(rev, __file__, ["--steps", str(args.steps), "--device", args.device,
                                           "--presets", *args.presets,
                                           "--precisions", *args.precisions])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["tiny", "laptop"])
    ap.add_argument("--precisions", nargs="+", default=["fp32", "bf16"],
                    choices=["fp32", "bf16"])
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--reference", action="store_true", help="add the reference-path rows")
    add_revision_arguments(ap, "add rows for git revision REV")
    args = ap.parse_args()
    global TOWN                                 # a baseline run reads that tree's samples
    TOWN = enter_package_root(args) / TOWN.relative_to(ROOT)
    import torch

    if not args.json:
        print(f"{torch.get_num_threads()} threads, torch {torch.__version__}, {args.device}")
    rows = []
    for preset in args.presets:
        for precision in args.precisions:
            for reference in ([False, True] if args.reference and not args.package_root
                              else [False]):
                if args.package_root:
                    try:
                        row = measure(preset, precision, args.steps, args.device, False)
                    except Exception as exc:  # noqa: BLE001 (an old revision may not run bf16)
                        row = {"preset": preset, "precision": precision,
                               "error": f"{type(exc).__name__}: {exc}"[:200]}
                    row["path"] = "baseline"
                    print(json.dumps(row), flush=True)
                    continue
                row = measure(preset, precision, args.steps, args.device, reference)
                rows.append(row)
                _print(row, "")
    if args.baseline and not args.package_root:
        base = _baseline(args.baseline, args)
        for row in base:
            _print(row, args.baseline[:9])
        rows += [row for row in base if "error" not in row]
    _print_ratios(rows)


def _print_ratios(rows: list[dict]) -> None:
    """Speed-ups measured in this run: each fast row against the reference and baseline rows
    of the same preset in fp32 (the step as it was)."""
    for fast in (r for r in rows if r["path"] == "fast"):
        for other in rows:
            if (other["preset"] == fast["preset"] and other["path"] != "fast"
                    and other["precision"] == "fp32"):
                print(f"{fast['preset']}: {fast['precision']} fast path is "
                      f"{other['s_per_step'] / fast['s_per_step']:.2f}x the fp32 "
                      f"{other['path']} step")


if __name__ == "__main__":
    main()
