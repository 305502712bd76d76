"""Scenarios per second for read + convert to arrays, on one core.

    python benchmarks/read_speed.py [FILE ...] [--repeat N]

Default files: the real WOMD samples in ../shared/data/real/womd (when present) and the
included hand-built scenes. Each file is read end to end (TFRecord framing, CRC checks,
protobuf parse, conversion to ``mgtr_ref.scenario.Scenario``) ``--repeat`` times; the best
run is reported, with the size of the scenes so that the figure can be scaled to real shards.
Run it with ``taskset -c 0`` (or OMP_NUM_THREADS=1) to pin it to one core.
"""
import argparse
import time
from pathlib import Path

from mgtr_ref.io import iter_scenarios, read_scenarios, write_scenarios

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "real" / "womd"


def bench(path: Path, repeat: int) -> None:
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        scenes = list(iter_scenarios(path))
        best = min(best, time.perf_counter() - start)
    points = sum(len(getattr(f, "polyline", getattr(f, "polygon", [0])))
                 for s in scenes for f in s.map_features)
    agents = sum(len(s.tracks) for s in scenes)
    size_mb = path.stat().st_size / 1e6
    print(f"{path.name}: {len(scenes)} scenes, {size_mb:.1f} MB, {agents} tracks, "
          f"{points} map points -> {len(scenes) / best:.1f} scenes/s, {size_mb / best:.0f} MB/s")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("files", nargs="*", type=Path)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    files = args.files or sorted(REAL.glob("*.tfrecord")) + [ROOT / "data_samples" /
                                                            "handmade_intersection.tfrecord"]
    for path in files:
        bench(path, args.repeat)
    real = REAL / "motion_data_one_scenario.tfrecord"
    if not args.files and real.is_file():  # a 50-scene shard of real-size scenes
        shard = Path("/tmp/mgtr_ref_bench_shard.tfrecord")
        write_scenarios(shard, read_scenarios(real) * 50)
        bench(shard, args.repeat)
        shard.unlink()


if __name__ == "__main__":
    main()
