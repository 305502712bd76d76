"""Preprocessing speed: scenario -> model-ready samples, fresh and from the on-disk cache.

    python benchmarks/preprocess_speed.py [--preset paper|laptop|tiny] [--repeats 3]

Times ``scene_samples`` (map polylines at every granularity, LiDAR voxels and pooling, agent
polylines, context search, for every agent to predict) on the included sample scenes and, when
present, on the real WOMD scenario in ``../shared/data/real/womd`` (no LiDAR there), then
reading the same samples back from a ``SampleCache`` and collating a batch. One process.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from mgtr_ref.inputs import config as input_config
from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.inputs.sample_cache import SampleCache
from mgtr_ref.io import read_scenarios

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "real" / "womd" / "motion_data_one_scenario.tfrecord"


def _rate(scenes, fn, repeats: int) -> float:
    """Best samples per second of ``fn(scene)`` over all scenes."""
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        count = sum(len(fn(s)) for s in scenes)
        best = max(best, count / (time.perf_counter() - t0))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="paper", choices=["paper", "laptop", "tiny"])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    cfg = getattr(input_config, args.preset)()
    sets = {"sample scenes (with LiDAR)": read_scenarios(ROOT / "data_samples" /
                                                         "handmade_intersection.tfrecord")}
    if REAL.exists():
        sets["real WOMD scene (no LiDAR)"] = read_scenarios(REAL)
    print(f"preset {args.preset}: {cfg.num_map_tokens} map + {cfg.num_lidar_tokens} LiDAR "
          f"tokens, {torch.get_num_threads()} threads")
    for name, scenes in sets.items():
        fresh = _rate(scenes, lambda s: scene_samples(s, cfg), args.repeats)
        with tempfile.TemporaryDirectory() as tmp:
            cache = SampleCache(tmp, cfg)
            for s in scenes:
                cache.samples(s)
            cached = _rate(scenes, cache.samples, args.repeats)
        samples = [x for s in scenes for x in scene_samples(s, cfg)]
        t0 = time.perf_counter()
        collate(samples, cfg)
        per_sample = (time.perf_counter() - t0) / len(samples) * 1000
        print(f"{name}: {fresh:.1f} samples/s fresh, {cached:.1f} samples/s from the cache, "
              f"collate {per_sample:.2f} ms/sample")


if __name__ == "__main__":
    main()
