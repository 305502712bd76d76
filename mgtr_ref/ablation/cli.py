"""``mgtr-ref ablation``: the paper's Table III in one command (``mgtr_ref.ablation``).

    mgtr-ref ablation --protocol quick|laptop --out DIR [--data DIR] [--seeds 0 1 2]
                      [--rows ROW ...] [--device cuda] [--nproc N] [--workers N]
                      [--epochs N] [--train-scenes N] [--test-scenes N]

Without ``--data`` the protocol's scenes are simulated into ``DIR/data``. Run it again after a
stop: finished runs are skipped and an interrupted one resumes. ``--epochs``,
``--train-scenes`` and ``--test-scenes`` change the protocol (its name gains ``+custom``).

Deviations from the paper: see ``mgtr_ref.ablation.protocol``.
"""
from __future__ import annotations

import sys

from mgtr_ref.cli_checks import check_device, nonnegative_int, positive_int


def _ablation(args) -> None:
    from mgtr_ref.ablation.protocol import ABLATION_ROWS, PROTOCOLS
    from mgtr_ref.ablation.runner import run_ablation

    check_device(args.device)
    protocol = PROTOCOLS[args.protocol].with_overrides(
        seeds=args.seeds, epochs=args.epochs, train_scenes=args.train_scenes,
        test_scenes=args.test_scenes)
    results = run_ablation(protocol, args.out, data=args.data,
                           rows=tuple(args.rows or ABLATION_ROWS), device=args.device,
                           nproc=args.nproc, workers=args.workers,
                           command=" ".join(["mgtr-ref", *sys.argv[1:]]))
    rows = results["row_order"]
    print(f"{'row':<34}{'mAP':>16}{'minFDE':>16}")
    base = results["baseline"]
    print(f"{'constant velocity':<34}{base['mAP']['average']:>16.4f}"
          f"{base['minFDE']['average']:>16.3f}")
    for row in rows:
        m, f = results["rows"][row]["mAP/average"], results["rows"][row]["minFDE/average"]
        print(f"{results['titles'][row]:<34}{m['mean']:>9.4f} ± {m['std']:.3f}"
              f"{f['mean']:>9.3f} ± {f['std']:.2f}")


def add_command(sub) -> None:
    """Register ``mgtr-ref ablation``."""
    from mgtr_ref.ablation.protocol import ABLATION_ROWS, PROTOCOLS

    p = sub.add_parser("ablation", help="run the paper's Table III ablation (resumable)")
    p.add_argument("--protocol", choices=sorted(PROTOCOLS), default="quick")
    p.add_argument("--out", required=True, help="output folder (runs, results)")
    p.add_argument("--data", help="folder with train.tfrecord-* and test.tfrecord-* shards "
                   "(default: simulate them into OUT/data)")
    p.add_argument("--seeds", type=int, nargs="+", help="seeds (default: the protocol's)")
    p.add_argument("--rows", nargs="+", choices=ABLATION_ROWS,
                   help="rows of Table III, in order (default: all four)")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--nproc", type=positive_int, default=1,
                   help="training processes per run (torchrun; 1: none)")
    p.add_argument("--workers", type=nonnegative_int, default=2,
                   help="worker processes for simulation and preprocessing")
    p.add_argument("--epochs", type=positive_int, help="override the protocol's epochs")
    p.add_argument("--train-scenes", type=positive_int, help="override its training scenes")
    p.add_argument("--test-scenes", type=positive_int, help="override its test scenes")
    p.set_defaults(run=_ablation)
