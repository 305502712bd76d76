"""How fast ``mgtr-ref simulate`` writes scenes (SUMO traffic + LiDAR + TFRecord shards).

    python benchmarks/simulate_speed.py [--scenes 192] [--per-town 16 24 32] [--workers 2]

For each ``--per-town`` value, simulates ``--scenes`` scenes of fresh towns (validation seeds)
into a temporary directory and prints scenes/s, the towns used and the projected time of the
``laptop`` preset (4,000 + 500 + 500 scenes) at that rate. A town has a fixed cost (network,
map, 3-D world, SUMO's warm-up), so more scenes per town are faster, with fewer towns.
"""
from __future__ import annotations

import argparse
import tempfile
import time

from mgtr_ref.town.simulate import LAPTOP_SPLITS, SimulationConfig, simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=192)
    ap.add_argument("--per-town", type=int, nargs="+", default=[16, 24, 32])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    total = sum(LAPTOP_SPLITS.values())
    print(f"{'per town':>8} {'towns':>5} {'seconds':>8} {'scenes/s':>8} {'laptop preset':>13}")
    for per_town in args.per_town:
        config = SimulationConfig(scenes_per_town=per_town)
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            manifest = simulate(tmp, args.scenes, args.seed, "val", args.workers, config,
                                progress=False)
            seconds = time.perf_counter() - start
        rate = manifest["scenes"] / seconds
        print(f"{per_town:>8} {len(manifest['towns']):>5} {seconds:>8.1f} {rate:>8.2f} "
              f"{total / rate / 60:>10.1f} min")


if __name__ == "__main__":
    main()
