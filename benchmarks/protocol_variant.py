"""Train one Table III row of a protocol with some of the model's settings changed, and score
it on the protocol's test scenes beside constant velocity: the check a model change needs
before it becomes a default.

    python benchmarks/protocol_variant.py --data DIR --out DIR [--protocol quick]
        [--row baseline] [--seed 0] [--epochs N] [--threads 1]
        [--set decoder.anchor=kinematic --set loss.position_weight=0.5 ...]

``--data``: a folder with the protocol's ``train.tfrecord-*`` and ``test.tfrecord-*`` shards
(``mgtr-ref ablation --out DIR`` simulates them into ``DIR/data``). ``--set part.field=value``
changes one field of the run's config (``inputs``, ``encoder``, ``decoder``, ``loss``,
``train``; the value is read as JSON where it parses, else as a string). The run folder is
``--out/<row>-seed<seed>-<hash of the changes>``, so runs with other changes never mix and an
interrupted run resumes.

Printed: minFDE and miss rate per type at 3, 5 and 8 s and their averages over the horizons,
for the run and for constant velocity on the same scenes, then average mAP. Two of these run
side by side on 2 cores with ``--threads 1`` (the protocols' setting), about 6 min each for
``quick``.

Measured (``quick``, baseline row, seed 0, 100 test scenes; minFDE in m at 3 / 5 / 8 s, then
miss rate):

=====================  ===================  ===================  ===================  ======
anchor (loss)          vehicle              pedestrian           cyclist              mAP
=====================  ===================  ===================  ===================  ======
constant velocity      2.50 6.51 16.11      0.37 0.73 1.41       1.80 4.13 8.59       0.049
                       .466 .548 .613       .094 .119 .153       .395 .488 .540
line (the old default) 2.26 4.51 10.06      0.40 0.75 1.37       1.47 3.17 6.28       0.252
                       .556 .565 .569       .074 .069 .094       .465 .477 .506
kinematic              2.20 4.22 10.33      0.30 0.59 1.31       1.36 3.20 6.65       0.252
                       .382 .469 .575       .079 .064 .099       .221 .419 .529
kinematic, position    2.25 4.41 11.29      0.29 0.58 1.33       1.23 2.73 6.75       0.244
weight 0.5             .416 .452 .586       .084 .069 .113       .267 .349 .540
line, position 0.5     2.09 4.28 9.33       0.44 0.79 1.44       1.40 2.93 5.55       0.225
                       .573 .588 .608       .079 .099 .143       .465 .500 .506
=====================  ===================  ===================  ===================  ======

One seed each: a first look, not a verdict (``mgtr-ref ablation`` repeats rows over seeds).
"""
from __future__ import annotations

import argparse
import hashlib
import json
from dataclasses import replace
from pathlib import Path

TYPES = ("vehicle", "pedestrian", "cyclist")


def changed_config(config, settings: list[str]):
    """``config`` with each ``part.field=value`` of ``settings`` applied."""
    for item in settings:
        key, _, text = item.partition("=")
        part, _, name = key.partition(".")
        if not hasattr(config, part) or not hasattr(getattr(config, part), name):
            raise SystemExit(f"--set {item}: no config field {key!r}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        if isinstance(value, list):
            value = tuple(value)
        config = replace(config, **{part: replace(getattr(config, part), **{name: value})})
    return config


def table(metrics) -> dict[str, dict[str, list[float]]]:
    """{metric: {type: [3 s, 5 s, 8 s]}} of minFDE and miss rate from an evaluation."""
    return {metric: {t: [float(v) for v in metrics.values[metric][i]]
                     for i, t in enumerate(TYPES)} for metric in ("minFDE", "MissRate")}


def _print(name: str, rows: dict, mean_map: float) -> None:
    for metric, by_type in rows.items():
        cells = "  ".join(f"{t[:3]} " + " ".join(f"{v:6.3f}" for v in vals)
                          + f" |{sum(vals) / 3:6.3f}" for t, vals in by_type.items())
        print(f"{name:18s} {metric:9s} {cells}")
    print(f"{name:18s} average mAP {mean_map:.4f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--protocol", default="quick")
    ap.add_argument("--row", default="baseline")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], dest="settings")
    args = ap.parse_args()

    import torch

    from mgtr_ref.ablation.protocol import PROTOCOLS
    from mgtr_ref.ablation.runner import split_files
    from mgtr_ref.baselines import constant_velocity
    from mgtr_ref.metrics.evaluate import evaluate_predictions
    from mgtr_ref.training import read_all, train
    from mgtr_ref.training.predict import predict_scenarios

    torch.set_num_threads(args.threads)
    protocol = PROTOCOLS[args.protocol]
    config = protocol.config(args.row, args.seed)
    if args.epochs:
        config = replace(config, train=replace(config.train, epochs=args.epochs))
    config = changed_config(config, args.settings)
    tag = hashlib.sha1(" ".join(sorted(args.settings)).encode()).hexdigest()[:8]
    run_dir = args.out / f"{args.row}-seed{args.seed}-{tag}"
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "changes.json").write_text(json.dumps(sorted(args.settings)) + "\n")
    train_files, test_files = split_files(args.data, "train"), split_files(args.data, "test")
    model = train(config, train_files, run_dir, scenes=protocol.train_scenes, progress=False,
                  resume=(run_dir / "last.pt").exists(), cache_dir=args.out / "cache").eval()
    test = read_all(test_files)[:protocol.test_scenes]
    ours = evaluate_predictions(test, predict_scenarios(model, test))
    cv = evaluate_predictions(test, constant_velocity(test))
    print(f"{args.protocol} {args.row} seed {args.seed}, changes {args.settings or 'none'} "
          f"({run_dir})")
    _print("model", table(ours), ours.average("mAP"))
    _print("constant velocity", table(cv), cv.average("mAP"))


if __name__ == "__main__":
    main()
