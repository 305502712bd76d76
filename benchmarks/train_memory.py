"""Resident memory of training over its steps: does it stay flat when every batch is new?

    python benchmarks/train_memory.py [--preset laptop] [--precision bf16] [--steps 40]
                                      [--every 10] [--baseline REV]

Batches of the preset's batch size are drawn from the sample town's scenes, a new draw each
step as in training (so every step has other agent and token counts), and ``--steps`` AdamW
steps are run with the determinism ``train`` runs with. Every ``--every`` steps it prints the
resident set (``VmRSS``), the peak so far (``ru_maxrss``) and the mean seconds per step.
``--baseline REV`` runs the same afterwards on the package at git
revision ``REV`` (a temporary worktree), so the two are compared on one machine in one run.

What it showed (issue 14): before the sizes that vary were padded to buckets
(``mgtr_ref.model.shapes``), the ``laptop`` preset in bf16 kept growing (1.7 GB after 10 steps,
2.7 GB after 40); with them it stays at 1.6-1.7 GB (``--baseline a8e19f0``). fp32 was flat.
Run it alone: other processes on the same cores change the timings (not the memory).
"""
from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

from train_setup import TrainingBench, train_determinism
from worktree import add_revision_arguments, enter_package_root, run_at_revision

ROOT = Path(__file__).resolve().parents[1]
TOWN = ROOT / "data_samples" / "town" / "samples.tfrecord-00000-of-00001"


def resident_gb() -> float:
    """This process's resident set now, GB (Linux ``/proc/self/status``)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1e6
    raise RuntimeError("no VmRSS in /proc/self/status (Linux only)")


def measure(preset: str, precision: str, steps: int, every: int):
    """Yield one record every ``every`` steps (module docstring)."""
    import numpy as np

    bench = TrainingBench(TOWN, preset, precision)
    draw = np.random.default_rng(0)
    start = time.perf_counter()
    with train_determinism():                                         # as train() runs
        for step in range(1, steps + 1):
            bench.step(bench.batch(draw))                             # a new batch each step
            if step % every == 0:
                yield {"preset": preset, "precision": precision, "step": step,
                       "rss_gb": resident_gb(),
                       "peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
                       "s_per_step": (time.perf_counter() - start) / step}

def _print(row: dict, label: str) -> None:
    print(f"{label:<10}{row['preset']:>7} {row['precision']:>5}  step {row['step']:4d}  "
          f"RSS {row['rss_gb']:5.2f} GB  peak {row['peak_gb']:5.2f} GB  "
          f"{row['s_per_step']:.3f} s/step", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="laptop")
    ap.add_argument("--precision", default="bf16", choices=["fp32", "bf16"])
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--every", type=int, default=10)
    add_revision_arguments(ap, "then the same for git revision REV")
    args = ap.parse_args()
    global TOWN                                 # a baseline run reads that tree's samples
    TOWN = enter_package_root(args) / TOWN.relative_to(ROOT)
    for row in measure(args.preset, args.precision, args.steps, args.every):
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            _print(row, "")
    if args.baseline and not args.package_root:
        for row in run_at_revision(args.baseline, __file__,
                                   ["--preset", args.preset, "--precision", args.precision,
                                    "--steps", str(args.steps), "--every", str(args.every)]):
            _print(row, args.baseline[:9])


if __name__ == "__main__":
    main()
