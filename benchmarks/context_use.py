"""Does a trained model use its context? ``mgtr_ref.diagnostics.context_use`` on a checkpoint:
its predictions with each kind of token removed, how far each decoder layer moves its modes,
and the share of each loss term.

    python benchmarks/context_use.py [--checkpoint pretrained] [--data FILES ...]
                                     [--scenes N] [--json OUT]

``--checkpoint``: a run's ``last.pt`` or a shipped name (``pretrained``,
``pretrained-baseline``). ``--data``: TFRecord files, folders or globs (default: the sample
town). Printed, over every target of the first ``--scenes`` scenes:

* per kind removed (every agent but the target, the map, the LiDAR) and per group (all, each
  type, the LiDAR subsets): the mean endpoint displacement of the modes, weighted by their
  probabilities (m), and the total variation of the mode probabilities;
* per decoder layer: the medians of the modes' endpoint distance from the position the layer
  started from and from their goal, and of the learning mode's endpoint error beside its bare
  goal's;
* the weighted loss terms and their shares;
* minFDE, miss rate and mAP (official metrics) with nothing and with each kind removed.

On the shipped model (``pretrained``: the ``laptop`` protocol's full row, seed 0, kinematic
anchor) and the 16 sample-town scenes: removing the LiDAR moves the endpoints by 8 cm
(probabilities by 0.12 total variation; pedestrians' 6 cm and 0.26), removing the map by
0.28 m (0.37), the other agents by 2 cm (0.04); the three layers move their modes 0.30, 0.72
and 0.36 m, and the learning mode ends 3.73, 4.08 and 4.50 m from the truth where its bare goal
is 3.89 m from it; the auxiliary loss is 77 % of the total. The quick protocol's full row with
the line anchor, shipped before: LiDAR 4 cm (0.05), map 0.19 m (0.20), learning mode 3.13 m
against its goal's 2.37 m.

The ``laptop`` protocol's ``+ multi-granular LiDAR`` row (seed 0) on its 500 test scenes
(2,419 targets; ``--data`` the test shards, ``--scenes 500``): without the LiDAR the endpoints
move 8.6 cm (TV 0.125; pedestrians 5.5 cm and 0.196, ``pedestrian_unmapped`` 5.4 cm and
0.203), and pedestrian minFDE rises from 0.693 to 0.753 m, their miss rate from 0.083 to
0.098, average mAP falls from 0.243 to 0.236 (without the map: minFDE 3.025 to 3.342 m).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOWN = ROOT / "data_samples" / "town" / "samples.tfrecord-00000-of-00001"


def _print(report: dict) -> None:
    groups = [g for g, n in report["groups"].items() if n]
    print(f"{report['samples']} targets: " + ", ".join(f"{g} {report['groups'][g]}"
                                                    for g in groups))
    print("\nremoved    group                  endpoint move (m)  probability TV")
    for kind, by in report["masking"].items():
        for g in groups:
            v = by[g]
            print(f"{kind:10} {g:22} {v['endpoint_m']:17.3f}  {v['probability_tv']:14.3f}")
    print("\nlayer  from query (m)  from goal (m)  learning mode error (m)  its goal's (m)")
    for j, layer in enumerate(report["layers"], 1):
        print(f"{j:5}  {layer['from_query_m']:14.2f}  {layer['from_goal_m']:13.2f}  "
              f"{layer['learning_mode_error_m']:23.2f}  {layer['goal_error_m']:13.2f}")
    print("\nloss term  weighted   share")
    for term, v in report["loss"].items():
        print(f"{term:9} {v['weighted']:9.1f}  {100 * v['share']:5.1f} %")
    print("\nmetrics (average / vehicle / pedestrian / cyclist)")
    for name, by in report["metrics"].items():
        cells = "   ".join(f"{m} " + " / ".join(f"{by[m][t]:.3f}" for t in
                                                ("average", "vehicle", "pedestrian", "cyclist"))
                           for m in by)
        print(f"{name:15} {cells}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default="pretrained")
    ap.add_argument("--data", nargs="+", default=[str(TOWN)])
    ap.add_argument("--scenes", type=int, default=None, help="the first N scenes only")
    ap.add_argument("--json", type=Path, help="also write the report as JSON")
    args = ap.parse_args()

    from mgtr_ref.diagnostics import context_use
    from mgtr_ref.io.womd import scenario_files
    from mgtr_ref.training import read_all
    from mgtr_ref.training.checkpoints import load_checkpoint

    scenes = read_all(scenario_files(args.data))[: args.scenes]
    report = context_use(load_checkpoint(args.checkpoint), scenes)
    _print(report)
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
