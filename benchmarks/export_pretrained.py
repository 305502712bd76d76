"""Ship one run of an ablation folder as the package's pretrained weights, with its provenance,
and print how it compares with constant velocity where a reader will first meet it.

    python benchmarks/export_pretrained.py --from DIR --row motion_aware_search --seed 0
        --name pretrained [--git-commit SHA] [--trained-by "mgtr-ref ablation ..."]

``DIR``: an ablation folder (``mgtr-ref ablation --out DIR``) whose run
``runs/<row>-seed<seed>/`` has finished and been scored, beside ``runs/constant_velocity/``.
``--name``: ``pretrained`` (the full model) or ``pretrained-baseline``
(``mgtr_ref.model.pretrained.SHIPPED``). The weights are written by
``mgtr_ref.training.export_weights`` (no optimiser), and their JSON records the protocol,
the run, the command and commit that trained it, the date and CPU, the run's test metrics on
the held-out towns beside constant velocity's (averages and per type and horizon), and the
same on the 16 sample-town scenes (``data_samples/town``, a split that never trains).
``--git-commit``: the commit of the source the runs were trained with, where the folder's
records could not tell (a copy outside git records ``unknown``).

Printed: minFDE and miss rate per type at 3, 5 and 8 s, the model beside constant velocity,
on the test towns and on the sample town.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOWN = ROOT / "data_samples" / "town" / "samples.tfrecord-00000-of-00001"
TYPES = ("VEHICLE", "PEDESTRIAN", "CYCLIST")
HORIZONS = {5: "3 s", 9: "5 s", 15: "8 s"}


def _table(title: str, model: dict, base: dict) -> None:
    print(f"\n{title}: model / constant velocity")
    print("type          " + "".join(f"{f'{m} {h}':>22}" for m in ("minFDE", "MR")
                                     for h in HORIZONS.values()))
    for kind in TYPES:
        cells = []
        for metric in ("minFDE", "MissRate"):
            for step in HORIZONS:
                key = f"TYPE_{kind}_{step}"
                a, b = model[metric][key], base[metric][key]
                mark = "" if a < b else " =" if a == b else " !"
                cells.append(f"{a:9.3f} / {b:6.3f}{mark:2}")
        print(f"{kind.lower():12}" + "".join(f"{c:>22}" for c in cells))


def _on_town(checkpoint: Path) -> dict:
    """Official metrics of the checkpoint and of constant velocity on the sample town."""
    from mgtr_ref.baselines import constant_velocity
    from mgtr_ref.metrics.evaluate import evaluate_predictions
    from mgtr_ref.training import load_checkpoint, predict_scenarios, read_all

    scenes = read_all([TOWN])
    out = {}
    for name, predictions in (("model", predict_scenarios(load_checkpoint(checkpoint),
                                                          scenes)),
                              ("constant_velocity", constant_velocity(scenes))):
        metrics = evaluate_predictions(scenes, predictions)
        out[name] = {"average": {m: metrics.average(m) for m in ("minADE", "minFDE",
                                                                   "MissRate", "mAP")},
                     "by_type_and_horizon": metrics.official_dict()}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--from", dest="source", type=Path, required=True)
    ap.add_argument("--row", required=True)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--name", required=True, choices=("pretrained", "pretrained-baseline"))
    ap.add_argument("--git-commit")
    ap.add_argument("--trained-by")
    args = ap.parse_args()

    from mgtr_ref.ablation.results import machine
    from mgtr_ref.model.pretrained import SHIPPED
    from mgtr_ref.training import export_weights

    run = args.source / "runs" / f"{args.row}-seed{args.seed}"
    protocol = json.loads((args.source / "protocol.json").read_text())
    test = json.loads((run / "test_metrics.json").read_text())
    base = json.loads((args.source / "runs" / "constant_velocity" /
                       "test_metrics.json").read_text())
    results = args.source / "results.json"
    meta = json.loads(results.read_text())["meta"] if results.exists() else {}
    town = _on_town(run / "last.pt")
    about = {"name": args.name, "row": args.row, "seed": args.seed,
             "protocol": protocol,
             "trained_by": args.trained_by or meta.get("command", "unknown"),
             "git_commit": args.git_commit or meta.get("git_commit", "unknown"),
             "date": time.strftime("%Y-%m-%d", time.gmtime(run.joinpath("last.pt")
                                                             .stat().st_mtime)),
             "cpu": machine()["cpu"], "precision": protocol["precision"],
             "test_split": f"the first {protocol['test_scenes']} test scenes (towns that "
                           f"never train), data seed {protocol['data_seed']}",
             "test_metrics": test["average"],
             "test_metrics_by_type_and_horizon": test["by_type_and_horizon"],
             "constant_velocity_test_metrics": base["average"],
             "constant_velocity_test_metrics_by_type_and_horizon": base["by_type_and_horizon"],
             "sample_town": {"scenes": "data_samples/town (16 scenes, never trained on)",
                             **town}}
    out = export_weights(run / "last.pt", about, SHIPPED[args.name])
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB) and its JSON")
    _table(f"test towns ({protocol['test_scenes']} scenes)", test["by_type_and_horizon"],
           base["by_type_and_horizon"])
    _table("sample town (16 scenes)", town["model"]["by_type_and_horizon"],
           town["constant_velocity"]["by_type_and_horizon"])
    print("\n=: equal to constant velocity (a miss rate of 0 for both), !: above it")


if __name__ == "__main__":
    main()
