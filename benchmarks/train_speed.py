"""Training throughput (samples/s) of the MGTR presets on the CPU, on the included scenes.

    python benchmarks/train_speed.py [--presets tiny laptop] [--steps 10]

Each preset trains for ``--steps`` optimiser steps (after 2 warm-up steps) on batches of its own
batch size drawn from the included sample scenes, with intention goals spread at random (the
goals do not change the cost). Prints samples/s and seconds per step, forward + backward + AdamW.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.io import read_scenarios
from mgtr_ref.model.mgtr import MGTR, PRESETS

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["tiny", "laptop"], choices=sorted(PRESETS))
    ap.add_argument("--steps", type=int, default=10)
    args = ap.parse_args()
    scenes = read_scenarios(ROOT / "data_samples" / "handmade_intersection.tfrecord")
    print(f"{torch.get_num_threads()} threads")
    for name in args.presets:
        cfg = PRESETS[name]()
        torch.manual_seed(0)
        goals = np.random.default_rng(0).normal(size=(3, cfg.decoder.num_goals, 2)) * 20
        model = MGTR(cfg, goals.astype(np.float32))
        opt = torch.optim.AdamW(model.parameters(), lr=cfg.train.learning_rate)
        samples = [s for scene in scenes for s in scene_samples(scene, cfg.inputs)]
        size = cfg.train.batch_size
        batch = collate([samples[i % len(samples)] for i in range(size)], cfg.inputs)
        for step in range(args.steps + 2):
            if step == 2:
                t0 = time.perf_counter()
            loss = model.loss(batch)["total"]
            opt.zero_grad()
            loss.backward()
            opt.step()
        seconds = (time.perf_counter() - t0) / args.steps
        params = sum(p.numel() for p in model.parameters())
        print(f"{name:>7}: {params:>11,d} parameters, batch {size}, {seconds:.3f} s/step, "
              f"{size / seconds:.1f} samples/s")


if __name__ == "__main__":
    main()
