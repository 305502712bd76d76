"""Does a Table III row beat constant velocity? Per type, minFDE and miss rate at 3, 5 and 8 s
(means over seeds) and, for their average over the horizons, the row minus constant velocity
per seed with a seed-level 95 % interval (the seeds' training noise and the test scenes'
noise, as the ablation's steps, ``mgtr_ref.ablation.inference``).

    python benchmarks/beats_constant_velocity.py --out DIR [--row baseline] [--data DIR]
        [--protocol laptop] [--seeds 0 1 2]

``--out``: an ablation folder (``mgtr-ref ablation --out DIR``) with its scored runs
``runs/<row>-seed<s>/`` and ``runs/constant_velocity/``; ``--data``: its scenes (default
``DIR/data``). A row beats constant velocity on a type where the interval of the difference
lies below 0.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

TYPES = ("vehicle", "pedestrian", "cyclist")
METRICS = ("minFDE", "MissRate")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--data", type=Path)
    ap.add_argument("--row", default="baseline")
    ap.add_argument("--protocol", default="laptop")
    ap.add_argument("--seeds", type=int, nargs="+")
    args = ap.parse_args()

    from mgtr_ref.ablation.inference import seed_level, variance_parts
    from mgtr_ref.ablation.protocol import PROTOCOLS
    from mgtr_ref.ablation.records import first_scenarios
    from mgtr_ref.ablation.results import BASELINE, _draw_values, _evaluate
    from mgtr_ref.ablation.runner import split_files
    from mgtr_ref.metrics.bootstrap import scenario_draws
    from mgtr_ref.metrics.evaluate import evaluate_predictions
    from mgtr_ref.predictions import Predictions

    protocol = PROTOCOLS[args.protocol]
    seeds = args.seeds or list(protocol.seeds)
    data = args.data or args.out / "data"
    scenes = first_scenarios(split_files(data, "test"), protocol.test_scenes)
    runs = {s: Predictions.load(args.out / "runs" / f"{args.row}-seed{s}" /
                                "test_predictions.npz") for s in seeds}
    runs[BASELINE] = Predictions.load(args.out / "runs" / BASELINE / "test_predictions.npz")
    horizons = {name: evaluate_predictions(scenes, p).values for name, p in runs.items()}
    evaluated = _evaluate(runs, scenes)
    draws = scenario_draws(len(scenes), protocol.bootstrap_draws, seed=0)
    boot = {name: _draw_values(stats, draws) for name, (_, stats) in evaluated.items()}
    print(f"{args.row}, seeds {seeds}, {len(scenes)} test scenes; 3 s / 5 s / 8 s, mean over "
          f"seeds; then the row minus constant velocity averaged over the horizons")
    beaten = 0
    for metric in METRICS:
        for i, t in enumerate(TYPES):
            ours = np.mean([horizons[s][metric][i] for s in seeds], axis=0)      # (3,)
            cv = horizons[BASELINE][metric][i]
            key = f"{metric}/{t}"
            diffs = [evaluated[s][0][metric][t] - evaluated[BASELINE][0][metric][t]
                     for s in seeds]
            paired = np.stack([boot[s][key] - boot[BASELINE][key] for s in seeds], axis=1)
            level = seed_level(diffs, variance_parts(np.array(diffs), paired, len(scenes)),
                               mde=False)
            ci = level["ci95"]
            below = ci is not None and ci[1] < 0
            beaten += below and bool((ours < cv).all())
            print(f"{metric:8s} {t:10s} row {' '.join(f'{v:6.3f}' for v in ours)}  constant "
                  f"velocity {' '.join(f'{v:6.3f}' for v in cv)}  difference "
                  f"{' '.join(f'{d:+.3f}' for d in diffs)}, mean {level['mean']:+.3f} "
                  f"[{ci[0]:+.3f}, {ci[1]:+.3f}]" + ("  beats" if below else ""))
    print(f"beats constant velocity at every horizon and by the interval on {beaten} of "
          f"{len(METRICS) * len(TYPES)} (metric, type) cells")


if __name__ == "__main__":
    main()
