"""Does a preset fit the scenes it trains on? Train on the sample town (16 scenes, 35 targets)
with the default command's settings, or with some of them changed, and score the same scenes.

    python benchmarks/fit_town.py [--preset tiny] [--epochs N] [--learning-rate X]
        [--batch-size N] [--aux-weight X] [--velocity-weight X] [--grad-clip X]
        [--assignment nearest_goal|best_mode] [--decay-start N] [--decay-every N]
        [--anchor line|previous] [--position-weight X] [--seed N] [--out DIR]

Printed: how many targets end within 1 m of their true 8 s position with the best of the 6
predicted modes, the sorted errors, and per decoder layer (``mgtr_ref.diagnostics``) how far the
modes moved and how far the learning mode (the nearest goal's) ends from the truth beside its
bare goal. ``mgtr-ref train --preset tiny`` with its 150 default epochs is the reference.

Measured on 2 cores (tiny, seed 0, one run each, about 70 s at 150 epochs): the default fits
15 of 35; the pedestrians and the cyclist fit (each has an intention goal of its own), the
vehicles share 8 goals and end where their goal is: the learning mode's residual hardly
depends on the sample. Auxiliary weight 0.02 or 0, no velocity term, no gradient clipping,
learning rate 1e-3 or 1e-2, batch 2, an early decay, best-mode assignment, width 64: 15-18
each. Only training longer helps: 300 epochs fit 18, 600 fit 27.

Where the refinement is lost (tiny, seed 0, 150 epochs): the learning mode ends a median 0.93 m
from the truth after decoder layer 1 and 1.47 m after layer 2, whose means are anchored on the
straight line to layer 1's endpoint. ``--anchor previous`` (layer 2 refines layer 1's path): 15
of 35 (layer 1 1.78 m, layer 2 1.70 m); with ``--position-weight 0.5`` as well: 19 (seed 1: 20),
the learning mode a median 0.44 m (0.15 m) from the truth, but the targets that do not fit
are vehicles whose learning mode stays 2-13 m off, most with a confident probability; weight 2:
19. With the means' σ capped at 1 m (log σ ≤ 0, not an option: a probe of the NLL's σ²
scaling) and ``--anchor previous``: 24 (seed 1: 20). On the quick protocol's map row
(seeds 0, 1; one run each) ``--anchor previous --position-weight 0.5`` gave average mAP
0.2529 / 0.2229 against 0.2559 / 0.2351 and minFDE 3.555 / 3.358 m against 3.497 / 3.498 m:
no clear change, so neither is the default.
"""
from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TOWN = ROOT / "data_samples" / "town" / "samples.tfrecord-00000-of-00001"


def _config(args):
    from mgtr_ref.model.mgtr import PRESETS

    cfg = PRESETS[args.preset]()
    train = {k: v for k, v in (("epochs", args.epochs), ("learning_rate", args.learning_rate),
                               ("batch_size", args.batch_size), ("grad_clip", args.grad_clip),
                               ("decay_start_epoch", args.decay_start),
                               ("decay_every", args.decay_every), ("seed", args.seed))
             if v is not None}
    loss = {k: v for k, v in (("aux_weight", args.aux_weight),
                              ("velocity_weight", args.velocity_weight),
                              ("position_weight", args.position_weight),
                              ("assignment", args.assignment)) if v is not None}
    decoder = {"anchor": args.anchor} if args.anchor else {}
    return replace(cfg, train=replace(cfg.train, **train), loss=replace(cfg.loss, **loss),
                   decoder=replace(cfg.decoder, **decoder))


def endpoint_errors(model, scenes) -> np.ndarray:
    """(targets,) best-of-6 distance (m) from the true 8 s position, NaN where it is not valid."""
    from mgtr_ref.training import predict_scenarios

    pred = predict_scenarios(model, scenes)
    by_id = {s.scenario_id: s for s in scenes}
    out = []
    for r in range(len(pred)):
        scene = by_id[str(pred.scenario_id[r])]
        t, end = int(pred.track_index[r]), scene.current_time_index + 80
        ok = scene.tracks.valid[t, end]
        truth = scene.tracks.states[t, end, :2]
        out.append(np.linalg.norm(pred.trajectory[r][:, -1] - truth, axis=-1).min() if ok
                   else np.nan)
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--epochs", type=int)
    ap.add_argument("--learning-rate", type=float)
    ap.add_argument("--batch-size", type=int)
    ap.add_argument("--aux-weight", type=float)
    ap.add_argument("--velocity-weight", type=float)
    ap.add_argument("--grad-clip", type=float)
    ap.add_argument("--assignment", choices=["nearest_goal", "best_mode"])
    ap.add_argument("--decay-start", type=int)
    ap.add_argument("--decay-every", type=int)
    ap.add_argument("--anchor", choices=["line", "previous"])
    ap.add_argument("--position-weight", type=float)
    ap.add_argument("--seed", type=int)
    ap.add_argument("--out", type=Path, help="run directory (default: a temporary one)")
    args = ap.parse_args()

    from mgtr_ref.diagnostics import layer_refinement
    from mgtr_ref.inputs.sample import collate, scene_samples
    from mgtr_ref.training import read_all, train

    cfg = _config(args)
    scenes = read_all([TOWN])
    with tempfile.TemporaryDirectory() as tmp:
        model = train(cfg, [TOWN], args.out or tmp, progress=False).eval()
        errors = endpoint_errors(model, scenes)
    valid = errors[np.isfinite(errors)]
    print(f"{args.preset}, {cfg.train.epochs} epochs: {int((valid <= 1.0).sum())} of "
          f"{len(valid)} targets within 1 m at 8 s (median {np.median(valid):.2f} m, "
          f"max {valid.max():.2f} m)")
    print("sorted errors (m):", " ".join(f"{e:.2f}" for e in np.sort(valid)))
    batch = collate([s for scene in scenes for s in scene_samples(scene, cfg.inputs)],
                    cfg.inputs)
    for j, layer in enumerate(layer_refinement(model, batch), 1):
        print(f"layer {j}: modes move {layer['from_query_m']:.2f} m; the learning mode ends "
              f"{layer['learning_mode_error_m']:.2f} m from the truth "
              f"(its goal {layer['goal_error_m']:.2f} m)")


if __name__ == "__main__":
    main()
