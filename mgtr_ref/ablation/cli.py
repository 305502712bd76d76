"""``mgtr-ref ablation``: the paper's Table III in one command (``mgtr_ref.ablation``).

    mgtr-ref ablation [run] --protocol quick|laptop --out DIR [--data DIR] [--seeds 0 1 2]
                      [--rows ROW ...] [--parallel auto|N] [--device cuda] [--nproc N]
                      [--workers N]
                      [--epochs N] [--train-scenes N] [--test-scenes N] [--val-scenes N]
    mgtr-ref ablation report --from DIR        restate DIR's summary from its results.json
    mgtr-ref ablation plan --from DIR --effect 0.005 [--metric mAP/average] [--subset NAME]
                      [--power 0.8] [--scenes 500 1000 2000 5000]

Without ``--data`` the protocol's scenes are simulated into ``DIR/data``. Run it again after a
stop: finished runs are skipped and an interrupted one resumes. ``--parallel`` trains that many
runs side by side (default ``auto``: one per core on the CPU; a run's results do not depend on
it). ``--epochs``, ``--train-scenes``, ``--test-scenes`` and ``--val-scenes`` (0: no learning
curves) change the protocol (its name gains ``+custom``).
``report`` recomputes the seed-level inference of a results folder without its runs
(``mgtr_ref.ablation.stored``); ``plan`` prints the seeds and test scenes a step of
``--effect`` needs and the hours they take (``mgtr_ref.ablation.plan``).

Deviations from the paper: see ``mgtr_ref.ablation.protocol``.
"""
from __future__ import annotations

import argparse
import sys

from mgtr_ref.cli_checks import check_device, nonnegative_int, positive_float, positive_int


def _ablation(args) -> None:
    from mgtr_ref.ablation.protocol import ABLATION_ROWS, PROTOCOLS
    from mgtr_ref.ablation.runner import run_ablation

    if args.action != "run":
        return _report_or_plan(args)
    if args.out is None:
        raise ValueError("--out: required (the output folder of the runs and results)")
    check_device(args.device)
    protocol = PROTOCOLS[args.protocol].with_epochs(
        args.epochs, args.decay_start_epoch).with_overrides(
        seeds=args.seeds, train_scenes=args.train_scenes, test_scenes=args.test_scenes,
        val_scenes=args.val_scenes)
    if protocol.decay_start_epoch is not None:
        print(f"{protocol.epochs} epochs, the learning rate halving from epoch "
              f"{protocol.decay_start_epoch}")
    results = run_ablation(protocol, args.out, data=args.data,
                           rows=tuple(args.rows or ABLATION_ROWS), device=args.device,
                           nproc=args.nproc, workers=args.workers, parallel=args.parallel,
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
    from mgtr_ref.ablation.steps import primary

    print("each step, average mAP (seed-level 95 % interval; results.md has every column):")
    for row in rows[1:]:
        a = primary(results["differences"][row]["mAP/average"])
        ci = a["ci95"]
        interval = f"[{ci[0]:+.4f}, {ci[1]:+.4f}]" if ci else "(one seed: no interval)"
        print(f"  {results['titles'][row]:<32}{a['mean']:>+9.4f} {interval:<24}"
              f"{a.get('verdict', '')}")


def _report_or_plan(args) -> None:
    if args.source is None:
        raise ValueError(f"--from: required by 'mgtr-ref ablation {args.action}' (a results "
                         f"folder, e.g. book/results/laptop)")
    if args.action == "report":
        from mgtr_ref.ablation.stored import restate_folder

        restate_folder(args.source)
        return
    if args.effect is None:
        raise ValueError("--effect: required by 'mgtr-ref ablation plan' (the step to detect, "
                         "e.g. 0.005 average mAP)")
    from mgtr_ref.ablation.plan import DEFAULT_SCENES, plan

    plan(args.source, args.effect, args.metric, args.subset, args.power,
         args.scenes or DEFAULT_SCENES)


def _power(text: str) -> float:
    value = positive_float(text)
    if not 0.05 < value < 1:
        raise argparse.ArgumentTypeError(f"must be between 0.05 and 1, got {value}")
    return value


def _parallel(text: str):
    return text if text == "auto" else positive_int(text)


def add_command(sub) -> None:
    """Register ``mgtr-ref ablation``."""
    from mgtr_ref.ablation.protocol import ABLATION_ROWS, PROTOCOLS

    p = sub.add_parser("ablation", help="run the paper's Table III ablation (resumable), "
                       "restate its summary (report) or plan its seeds (plan)")
    p.add_argument("action", nargs="?", choices=("run", "report", "plan"), default="run",
                   help="run (default): train and score; report: restate a results folder's "
                   "summary; plan: seeds and test scenes for a given effect")
    p.add_argument("--protocol", choices=sorted(PROTOCOLS), default="quick")
    p.add_argument("--out", help="output folder (runs, results); needed by run")
    p.add_argument("--from", dest="source", help="results folder or results.json (report, "
                   "plan)")
    p.add_argument("--effect", type=positive_float, help="plan: the step to detect, in the "
                   "metric's units (e.g. 0.005 average mAP, 0.05 m minFDE)")
    p.add_argument("--metric", default="mAP/average", help="plan: <metric>/<type or average> "
                   "(default mAP/average)")
    p.add_argument("--subset", help="plan: a subset of the results (pedestrian_unmapped, "
                   "vehicle_construction)")
    p.add_argument("--power", type=_power, default=0.8, help="plan: power (default 0.8)")
    p.add_argument("--scenes", type=positive_int, nargs="+",
                   help="plan: test-set sizes to plan for (default 500 1000 2000 5000)")
    p.add_argument("--data", help="folder with train.tfrecord-* and test.tfrecord-* shards "
                   "(default: simulate them into OUT/data)")
    p.add_argument("--seeds", type=nonnegative_int, nargs="+",
                   help="seeds (default: the protocol's)")
    p.add_argument("--rows", nargs="+", choices=ABLATION_ROWS,
                   help="rows of Table III, in order (default: all four)")
    p.add_argument("--parallel", type=_parallel, default="auto", metavar="auto|N",
                   help="runs trained side by side (auto: one per core on the CPU, one on a "
                   "GPU or with --nproc > 1)")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--nproc", type=positive_int, default=1,
                   help="training processes per run (torchrun; 1: none)")
    p.add_argument("--workers", type=nonnegative_int, default=2,
                   help="worker processes for simulation and preprocessing")
    p.add_argument("--epochs", type=positive_int, help="override the protocol's epochs (the "
                   "learning rate's decayed tail keeps its length)")
    p.add_argument("--decay-start-epoch", type=nonnegative_int,
                   help="the epoch the learning rate starts halving (default: the preset's, "
                        "moved with --epochs)")
    p.add_argument("--train-scenes", type=positive_int, help="override its training scenes")
    p.add_argument("--test-scenes", type=positive_int, help="override its test scenes")
    p.add_argument("--val-scenes", type=nonnegative_int,
                   help="override its validation scenes, scored after every epoch for the "
                        "learning curves (0: none)")
    p.set_defaults(run=_ablation)
