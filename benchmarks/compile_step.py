"""Is ``torch.compile`` worth it for a Table III run? The training step of a preset, eager and
compiled (inductor), side by side in one run: the compile time and the steady step time.

    python benchmarks/compile_step.py [--preset small] [--steps 14] [--threads 2]

Both paths step the same model from the same seed on batches drawn from the sample town as
training draws them (forward, backward, AdamW), under ``train``'s determinism. Printed: each
step's time (the compiled path's first steps include compiling, and a new batch shape compiles
again), the median of the steps after the first two, and the compile time in minutes set against
the number of steps a ``quick`` run takes. Measured on 2 cores (``small``, fp32): compiling took
4.5 minutes and hit the recompile limit on the masks' varying shapes, for steps 9 % faster
(0.248 against 0.272 s), while a quick run trains for about 4 minutes: the runner keeps the
eager path.

Run it alone: another process on the same cores slows both paths.
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from train_setup import TrainingBench, train_determinism

ROOT = Path(__file__).resolve().parents[1]
TOWN = ROOT / "data_samples" / "town" / "samples.tfrecord-00000-of-00001"


def _steps(compiled: bool, preset: str, steps: int) -> list[float]:
    import numpy as np
    import torch

    with train_determinism():
        bench = TrainingBench(TOWN, preset, "fp32")
        loss_of = (torch.compile(bench.model.loss, dynamic=False) if compiled
                   else bench.model.loss)
        rng, times = np.random.default_rng(0), []
        for _ in range(steps):
            batch = bench.batch(rng)
            tic = time.perf_counter()
            loss = loss_of(batch)["total"]
            bench.opt.zero_grad()
            loss.backward()
            bench.opt.step()
            times.append(time.perf_counter() - tic)
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="small")
    ap.add_argument("--steps", type=int, default=14)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    import torch

    from mgtr_ref.ablation.protocol import PROTOCOLS

    torch.set_num_threads(args.threads)
    medians = {}
    for compiled in (False, True):
        name = "compiled" if compiled else "eager"
        times = _steps(compiled, args.preset, args.steps)
        medians[name] = statistics.median(times[2:])
        print(f"{name:<9} steps (s): " + " ".join(f"{t:.2f}" for t in times))
        print(f"{name:<9} median after two: {medians[name]:.3f} s/step")
        if compiled:
            extra = sum(times) - medians[name] * len(times)
            quick = PROTOCOLS["quick"]
            print(f"compile time: {extra / 60:.1f} min, against a quick run of about "
                  f"{quick.epochs} epochs x 125 steps = {quick.epochs * 125} steps")
    print(f"speed-up of a compiled step: {medians['eager'] / medians['compiled']:.2f}x")


if __name__ == "__main__":
    main()
