"""Sample-town speed and realism: simulate towns, time them, and print the statistics.

    python benchmarks/town_report.py [--towns 4] [--workers 2] [--seed 0]

Prints scenes/s of ``mgtr-ref simulate`` (with LiDAR, on ``--workers`` processes), then for
the same towns (in this process): speed, acceleration, step and heading-error figures per agent
kind, where pedestrians walk, entries against red lights, and over the scenes: the share of
pedestrians' future positions on LiDAR-visible walkable ground that the map does not show,
lane closures, and the LiDAR class histogram.
"""
from __future__ import annotations

import argparse
import json
import tempfile
from collections import Counter

import numpy as np

from mgtr_ref.town.network import build_network, load_network, random_town
from mgtr_ref.town.simulate import SimulationConfig, simulate, town_seeds
from mgtr_ref.town.stats import (lane_changes, pedestrian_surfaces, red_light_entries,
                                 scene_effects, traffic_statistics)
from mgtr_ref.town.traffic import simulate_traffic
from mgtr_ref.town.womd_map import network_map
from mgtr_ref.town.world import build_world
from dataclasses import replace


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--towns", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    config = SimulationConfig()
    with tempfile.TemporaryDirectory() as tmp:
        manifest = simulate(tmp, args.towns * config.scenes_per_town, args.seed, "report",
                            args.workers, config, progress=False)
        from mgtr_ref.io import iter_scenarios

        scenes = [s for f in sorted(__import__("pathlib").Path(tmp).glob("report.tfrecord*"))
                  for s in iter_scenarios(f)]
    print(f"simulate: {manifest['scenes']} scenes in {manifest['seconds']} s = "
          f"{manifest['scenes'] / manifest['seconds']:.2f} scenes/s with LiDAR, "
          f"{args.workers} workers")
    effects = [scene_effects(s) for s in scenes]
    total = sum(e["pedestrian_future_positions"] for e in effects)
    share = sum(e["on_visible_unmapped_walkable"] * e["pedestrian_future_positions"]
                for e in effects) / max(total, 1)
    print(f"pedestrian future positions on LiDAR-visible walkable ground off the map: "
          f"{share:.1%} of {total}")
    print("LiDAR points per class:", json.dumps(manifest["lidar_points_per_class"]))
    print("tracks to predict:", manifest["tracks_to_predict_per_type"])
    for index, seed in enumerate(town_seeds(args.seed, "report", args.towns)):
        rng = np.random.default_rng(seed)
        spec = random_town(rng, f"town{index:04d}")
        with tempfile.TemporaryDirectory() as tmp:
            path = build_network(spec, tmp)
            net = load_network(path)
            demand = replace(config.demand, duration=config.scenes_per_town * 9.1 + 1.0,
                             seed=int(rng.integers(1 << 30)))
            log = simulate_traffic(path, net, demand)
            features, table, _ = network_map(net, rng)
            world = build_world(net, features, table, log.works, rng)
        print(f"\n{spec.name}: {spec.layout}, {spec.lanes} lane(s), {spec.speed:.1f} m/s, "
              f"bike lanes {spec.bike_lanes}, works {log.works}")
        for kind, row in traffic_statistics(log).items():
            print(f"  {kind:>6}: " + ", ".join(f"{k} {v:.2f}" for k, v in row.items()))
        print("  walkers:", {k: round(v, 3) for k, v in pedestrian_surfaces(log, world,
                                                                          features).items()})
        print("  signals:", red_light_entries(log, table, features))
        print("  lane changes:", {k: round(v, 3) for k, v in lane_changes(log).items()})
        print("  kinds:", dict(Counter(log.kinds)))


if __name__ == "__main__":
    main()
