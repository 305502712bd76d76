"""What a trained model leaves unused (``mgtr_ref.residual_probe``): fit a nonlinear probe of
the learning mode's remaining 8 s error on training scenes, score it on held-out scenes, per
agent type and feature block.

    python benchmarks/residual_probe.py --checkpoint RUN/last.pt --train FILES ...
        --test FILES ... [--train-scenes 400] [--test-scenes 100] [--seed 0]

Printed per type: the targets, the mean remaining error (m), and for each block combination
the held-out R² and the mean error after the probe's correction. R² about 0 or below: the
block holds nothing the model missed; above 0: information in the model's own inputs that
its regression head did not use.

Measured (2026-12-25; the LiDAR control's data at P = 1, town-6, the quick protocol's
``+ multi-granular LiDAR`` row, seed 0, 400 training and 100 test scenes): see
``book/results/lidar-control/README.md``, section "What the model leaves unused".
"""
from __future__ import annotations

import argparse

from mgtr_ref.scenario import ObjectType


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--train", nargs="+", required=True, help="TFRecord files, folders or globs")
    ap.add_argument("--test", nargs="+", required=True)
    ap.add_argument("--train-scenes", type=int, default=400)
    ap.add_argument("--test-scenes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import torch

    from mgtr_ref.io.womd import scenario_files
    from mgtr_ref.residual_probe import probe_rows, residual_probe
    from mgtr_ref.training import read_all
    from mgtr_ref.training.checkpoints import load_checkpoint

    torch.manual_seed(args.seed)
    model = load_checkpoint(args.checkpoint)
    train = probe_rows(model, read_all(scenario_files(args.train))[: args.train_scenes])
    test = probe_rows(model, read_all(scenario_files(args.test))[: args.test_scenes])
    report = residual_probe(train, test, seed=args.seed)
    print(f"{args.checkpoint}: the learning mode's remaining 8 s error, probed on "
          f"{len(train['type'])} training and {len(test['type'])} held-out targets")
    print("type        train  test  error (m)  block               R²   error after (m)")
    for kind, entry in report.items():
        name = ObjectType(kind).name.lower()
        for i, (blocks, v) in enumerate((k, v) for k, v in entry.items() if isinstance(v, dict)):
            head = (f"{name:10} {entry['train']:6} {entry['test']:5} {v['error_m']:10.2f}"
                    if i == 0 else " " * 33)
            print(f"{head}  {blocks:15} {v['r2']:+7.3f}  {v['probed_error_m']:14.2f}")


if __name__ == "__main__":
    main()
