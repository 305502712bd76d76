"""``mgtr-ref lidar-pretrain``: the command line of ``mgtr_ref.lidar_net.pretrain``.

    mgtr-ref lidar-pretrain --train DIR [DIR ...] --val DIR [DIR ...] --out FILE
                            [--epochs E] [--batch B] [--lr LR] [--seed S]

``--train`` and ``--val`` take ``mgtr-ref simulate`` output directories (or TFRecord files);
use towns of other splits for ``--val``. Writes the checkpoint ``FILE`` and ``FILE.json``
(command, data, per-epoch loss and validation mIoU, the best epoch's per-class IoU) and prints
the per-class IoU. torch is imported only when the command runs.

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

from mgtr_ref.cli_checks import (nonnegative_int, positive_float, positive_int,
                                 refuse_overwriting_inputs)


def add_command(sub) -> None:
    """Register ``mgtr-ref lidar-pretrain`` on an argparse subparsers object."""
    p = sub.add_parser("lidar-pretrain", help="train the LiDAR segmentation network")
    p.add_argument("--train", nargs="+", required=True,
                   help="simulate output directories (or TFRecord files) to train on")
    p.add_argument("--val", nargs="+", required=True, help="sweeps of towns not in --train")
    p.add_argument("--epochs", type=positive_int,
                   help="passes over the training sweeps (default 12)")
    p.add_argument("--batch", type=positive_int, help="sweeps per step (default 4)")
    p.add_argument("--lr", type=positive_float, help="AdamW learning rate (default 3e-3)")
    p.add_argument("--seed", type=nonnegative_int,
                   help="seed of weights, order and augmentation (0)")
    p.add_argument("--out", required=True, help="checkpoint to write (+ .json report)")
    p.set_defaults(run=_run)


def _run(args) -> None:
    from dataclasses import replace

    from mgtr_ref.io import scenario_files
    from mgtr_ref.lidar_net.pretrain import PretrainConfig, pretrain

    given = {k: getattr(args, k) for k in ("epochs", "batch", "lr", "seed")
             if getattr(args, k) is not None}
    config = replace(PretrainConfig(), **given)
    train, val = scenario_files(args.train, "--train"), scenario_files(args.val, "--val")
    print(f"--train: {len(train)} file(s), --val: {len(val)} file(s)", file=sys.stderr)
    shared = sorted({f.resolve() for f in train} & {f.resolve() for f in val})
    if shared:
        raise ValueError(f"--train and --val share {len(shared)} file(s), e.g. {shared[0]}: "
                         f"validate on other towns (name the split's files)")
    out = Path(args.out)
    refuse_overwriting_inputs({"--out": out, "--out (report)": out.with_name(out.name + ".json")},
                              {"--train": train, "--val": val})
    if not out.parent.is_dir() or not os.access(out.parent, os.W_OK):
        raise ValueError(f"--out {out}: {out.parent} is not a writable directory (checked "
                         "before training, so that no training is lost)")
    meta = pretrain(train, val, args.out, config, command="mgtr-ref " + " ".join(sys.argv[1:]))
    for name, value in meta["val_iou"].items():
        print(f"{name:>18} {value:.3f}")
    print(f"best epoch {meta['best_epoch']} of {config.epochs}, {meta['seconds']} s -> "
          f"{args.out}")
