"""Time per sweep of the frozen LiDAR extractor, and its per-class IoU, on the sample scenes.

    python benchmarks/lidar_extractor_speed.py [--data FILE ...] [--threads 2] [--repeat 3]

For each sweep: voxelisation, the network, the 57-d features (``extract``), and the pooling
into the 0.8 m / 1.6 m tokens (``lidar_voxels``), timed separately (best of ``--repeat``).
Then the per-point IoU of every class that occurs, over the same sweeps.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from mgtr_ref.inputs.config import paper
from mgtr_ref.inputs.lidar_voxels import lidar_voxels
from mgtr_ref.io import read_scenarios
from mgtr_ref.lidar_net.extractor import extract, load_extractor
from mgtr_ref.lidar_net.pretrain import confusion, iou_table
from mgtr_ref.lidar_net.voxelize import voxelize


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", nargs="+",
                    default=["data_samples/town/samples.tfrecord-00000-of-00001"])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    net, _ = load_extractor()
    sweeps = [s.lidar for f in args.data for s in read_scenarios(f) if s.lidar is not None]
    config = paper()
    rows = []
    for sweep in sweeps:
        rows.append((len(sweep.points), len(voxelize(sweep.points, net.grid)),
                     best(lambda s=sweep: voxelize(s.points, net.grid), args.repeat),
                     best(lambda s=sweep: extract(s.points, net), args.repeat),
                     best(lambda s=sweep: lidar_voxels(s, config), args.repeat)))
    points, voxels, vox_t, ext_t, tok_t = np.array(rows).T
    print(f"{len(sweeps)} sweeps, {args.threads} threads: {points.mean():.0f} points and "
          f"{voxels.mean():.0f} voxels a sweep")
    print(f"voxelise {vox_t.mean():.3f} s | extract (voxelise + network + 57-d) "
          f"{ext_t.mean():.3f} s (max {ext_t.max():.3f}) | + pooling into tokens "
          f"{tok_t.mean():.3f} s a sweep")
    scores = iou_table(confusion(net, [(s.points, s.labels) for s in sweeps]))
    for name, value in scores.items():
        print(f"{name:>18} {value:.3f}")


if __name__ == "__main__":
    main()
