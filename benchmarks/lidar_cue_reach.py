"""Where the LiDAR control's cue gets lost on its way to the model: on a split simulated with
``mgtr-ref simulate --lidar-cue 1``, for each target, follow the posts along its true future
through the three places they can drop out.

    python benchmarks/lidar_cue_reach.py --data DIR [--split test] [--scenes 12]
                                         [--preset small] [--row multi_granular_lidar]
                                         [--lidar-tokens N] [--pool-factors F ...]

1. **Seen**: posts with a LiDAR point of class POLE within 0.5 m (the sweep's true labels).
2. **Recognised**: what the frozen extractor predicts for the voxels holding those points
   (``mgtr_ref.lidar_net.extract``; its class one-hot is part of every LiDAR token).
3. **Kept**: posts with one of the target's kept LiDAR tokens (the ``num_lidar_tokens``
   nearest the search centre, every granularity) within 1 m, in the target's frame.

Printed per agent type: targets, posts per future, and the shares seen and kept; then the
extractor's classes of post points. Everything comes from the data and the shipped extractor:
no model is trained. ``--lidar-tokens`` and ``--pool-factors`` replace the preset's
``num_lidar_tokens`` and ``lidar_pool_factors``, to see what another budget would keep.
"""
from __future__ import annotations

import argparse
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np

from mgtr_ref.inputs.frames import AgentFrame
from mgtr_ref.inputs.sample import scene_samples
from mgtr_ref.io import iter_scenarios
from mgtr_ref.lidar_net.extractor import CENTRE_SLICE, extract
from mgtr_ref.model.mgtr import ABLATION_ROWS, PRESETS, ablation
from mgtr_ref.scenario import LidarClass, ObjectType
from mgtr_ref.town.cues import path_posts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--scenes", type=int, default=12)
    ap.add_argument("--preset", default="small", choices=sorted(PRESETS))
    ap.add_argument("--row", default="multi_granular_lidar", choices=ABLATION_ROWS)
    ap.add_argument("--lidar-tokens", type=int)
    ap.add_argument("--pool-factors", type=int, nargs="+")
    args = ap.parse_args()
    inputs = ablation(PRESETS[args.preset](), args.row).inputs
    if args.lidar_tokens:
        inputs = replace(inputs, num_lidar_tokens=args.lidar_tokens)
    if args.pool_factors:
        inputs = replace(inputs, lidar_pool_factors=tuple(args.pool_factors))
    files = sorted(args.data.glob(f"{args.split}.tfrecord-*"))
    scenes = [s for f in files for s in iter_scenarios(f)][: args.scenes]
    tally = {t: Counter() for t in (ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.CYCLIST)}
    classes: Counter = Counter()
    for scene in scenes:
        sweep = scene.lidar
        world = sweep.points_world()[:, :2]
        pole = sweep.labels == LidarClass.POLE
        voxels = extract(sweep.points)
        point_class = np.zeros(len(sweep.labels), np.int64)      # 0: outside the grid
        point_class[voxels.voxels.kept] = voxels.classes[voxels.voxels.point_voxel]
        for sample, required in zip(scene_samples(scene, inputs), scene.tracks_to_predict,
                                    strict=True):
            track = required.track_index
            posts = path_posts(scene.tracks.states[track], scene.tracks.valid[track])
            counts = tally[ObjectType(int(scene.tracks.object_types[track]))]
            counts["targets"] += 1
            counts["posts"] += len(posts)
            if not len(posts):
                continue
            gap = np.linalg.norm(posts[None, :, :2] - world[pole][:, None], axis=-1)
            seen = gap.min(0) < 0.5 if pole.any() else np.zeros(len(posts), bool)
            counts["seen"] += int(seen.sum())
            on_posts = pole.copy()
            on_posts[pole] = gap.min(1) < 0.5
            classes.update(LidarClass(int(c)).name for c in point_class[on_posts] if c)
            tokens = sample.lidar_features[:, CENTRE_SLICE][:, :2]
            if len(tokens):
                frame = AgentFrame(sample.origin, float(sample.heading))
                local = frame.points(posts[:, :3])[:, :2]                # (M, 2) its frame
                near = np.linalg.norm(local[:, None] - tokens[None], axis=-1).min(1) < 1.0
                counts["kept"] += int(near.sum())
    print(f"{len(scenes)} scenes of {args.data} ({args.split}), {args.row} inputs of "
          f"{args.preset}: {inputs.num_lidar_tokens} LiDAR tokens a target, pooled by "
          f"{inputs.lidar_pool_factors}")
    for kind, c in tally.items():
        posts = max(c["posts"], 1)
        print(f"  {kind.name.lower():<10} {c['targets']:>4} targets, "
              f"{c['posts'] / max(c['targets'], 1):5.1f} posts a future; seen "
              f"{c['seen'] / posts:6.1%}, by a kept token {c['kept'] / posts:6.1%}")
    total = max(sum(classes.values()), 1)
    print("  the extractor's class of post points: " + ", ".join(
        f"{name.lower()} {n / total:.0%}" for name, n in classes.most_common(6)))


if __name__ == "__main__":
    main()
