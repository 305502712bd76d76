"""Does a preset fit the scenes it trains on? Train on the sample town (16 scenes, 35 targets)
with the default command's settings, or with some of them changed, and score the same scenes.

    python benchmarks/fit_town.py [--preset tiny] [--epochs N] [--learning-rate X]
        [--batch-size N] [--aux-weight X] [--velocity-weight X] [--grad-clip X]
        [--assignment nearest_goal|best_mode] [--decay-start N] [--decay-every N]
        [--anchor kinematic|line|previous] [--position-weight X] [--seed N] [--out DIR]

Printed: how many targets end within 1 m of their true 8 s position with the best of the 6
predicted modes, the sorted errors, and per decoder layer (``mgtr_ref.diagnostics``) how far the
modes moved and how far the learning mode (the nearest goal's) ends from the truth beside its
bare goal. ``mgtr-ref train --preset tiny`` with its defaults is the reference.

Measured on 2 cores (tiny, one run each; ``tests/test_overfit.py`` asserts the first line):

==============================================================  =============  ======
settings                                                        fit (of 35)    time
==============================================================  =============  ======
defaults: kinematic anchor, full batch (64), 1,500 epochs       33 (seed 0)    ~250 s
  1,000 epochs (halved every 50 from 800)                       32             170 s
  + position weight 0.5 (batch 35, halved every 67 from 800)    32, 32, 33     155 s
  learning rate 1e-2                                            28
line anchor, full batch, 1,000 epochs                           28
line anchor, full batch, 1,000 epochs, learning rate 1e-2       31
line anchor, batches of 12, 600 epochs                          23
line anchor, batches of 4, 150 / 300 / 600 epochs (the old)     15 / 18 / 28   70 s
==============================================================  =============  ======

Why the old default fitted 15: the vehicles share 8 goals and, with the line anchor (every
mode at constant speed towards its goal), the 8 vehicles of one goal predicted nearly the same
path whatever their speed (7.0-8.0 m after 1 s for speeds of 4.8-12.6 m/s). The decoder's
content did differ between them; a fresh regression head trained alone on that content,
full-batch, fitted 20-22 in 150 steps and 29-34 in 1,000: the fit needs steps, not capacity.
A plain MLP on the target's own history fits 6-21 in 150 epochs of batches of 4 (whatever its
scaling) and cannot fit the 4 targets whose histories are identical to others' (a vehicle
starting from rest among 5 that stay): those need the context. With batches of 4: auxiliary
weight 0.02 or 0, no velocity term, no gradient clipping, learning rate 1e-3 or 1e-2, batch 2,
an early decay, best-mode assignment, width 64, β-NLL (β 0.5, 1): 15-18 each;
``--anchor previous --position-weight 0.5``: 19 (seed 1: 20).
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
    ap.add_argument("--anchor", choices=["kinematic", "line", "previous"])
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
