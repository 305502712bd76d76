"""What the Table III model can see, row by row: how far its tokens reach, whether LiDAR
reaches the target's token, and what a step costs, for a preset's budgets or changed ones.

    python benchmarks/protocol_reach.py [--preset small] [--data FILES ...] [--scenes N]
        [--map-tokens N] [--lidar-tokens N] [--neighbours K] [--steps 3] [--threads 2]

For each row of Table III (``mgtr_ref.model.mgtr.ablation``) the samples of the scenes' targets
are made with the row's inputs, and ``mgtr_ref.diagnostics.token_reach`` is printed over them
(medians, and shares over the targets): the farthest map and LiDAR token from the search centre,
the map token nearest the target, the share of targets whose own token receives LiDAR
information within the encoder's layers, and the share of LiDAR tokens within 3 m of the true
path. Then the seconds of one training step (forward, backward, AdamW) on a batch of the
preset's size, the median of ``--steps`` after one warm-up. Reach does not depend on the
weights: the model is untrained.

Measured with ``small`` on the 16 sample-town scenes (35 targets): the map tokens reach 51.8 m
from the search centre in the baseline row and 22.5 m in the others (both granularities share
Ñ_m = 128), the nearest map token is 9.6 m from the target in the multi-granular rows (the
fixed offset centres the map search 30 m ahead), LiDAR reaches 7.6 / 8.3 m and reaches the
target's token in 100 % / 80 % of the targets, 40 % / 39 % of the LiDAR tokens lie within
3 m of the true path (the LiDAR row, whose LiDAR is searched around the agent / motion-aware
search; with the LiDAR row's tokens 30 m ahead, as before ``lidar_fixed_offset``: 10.0 m,
60 %, 23 %). Ñ_m 384, Ñ_l 128: 52.5 m; the
paper's 768, 256, k = 32: 95.4 m. Run it alone for the step times.
"""
from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TOWN = ROOT / "data_samples" / "town" / "samples.tfrecord-00000-of-00001"


def _config(args, row: str):
    from mgtr_ref.model.mgtr import PRESETS, ablation

    cfg = PRESETS[args.preset]()
    inputs = {k: v for k, v in (("num_map_tokens", args.map_tokens),
                                ("num_lidar_tokens", args.lidar_tokens)) if v is not None}
    cfg = replace(cfg, inputs=replace(cfg.inputs, **inputs))
    if args.neighbours is not None:
        cfg = replace(cfg, encoder=replace(cfg.encoder, num_neighbors=args.neighbours))
    return ablation(cfg, row)


def _step_seconds(model, cfg, samples, steps: int) -> float:
    import torch

    from mgtr_ref.inputs.sample import collate
    from mgtr_ref.runtime import deterministic
    from mgtr_ref.training import optimizer

    rng = np.random.default_rng(0)
    opt = optimizer(model, cfg.train, "cpu")
    model.train()
    times = []
    with deterministic():
        for _ in range(steps + 1):
            chosen = rng.choice(len(samples), min(cfg.train.batch_size, len(samples)),
                                replace=False)
            batch = collate([samples[i] for i in chosen], cfg.inputs)
            tic = time.perf_counter()
            loss = model.loss(batch)["total"]
            opt.zero_grad()
            loss.backward()
            opt.step()
            times.append(time.perf_counter() - tic)
    torch.set_grad_enabled(True)
    return statistics.median(times[1:])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="small")
    ap.add_argument("--data", nargs="+", default=[str(TOWN)])
    ap.add_argument("--scenes", type=int, help="the first N scenes only")
    ap.add_argument("--map-tokens", type=int, help="Ñ_m (default: the preset's)")
    ap.add_argument("--lidar-tokens", type=int, help="Ñ_l (default: the preset's)")
    ap.add_argument("--neighbours", type=int, help="k of the local attention")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()

    import torch

    from mgtr_ref.diagnostics import token_reach
    from mgtr_ref.inputs.sample import collate, scene_samples
    from mgtr_ref.io.womd import scenario_files
    from mgtr_ref.model.mgtr import ABLATION_ROWS, MGTR
    from mgtr_ref.training import read_all

    torch.set_num_threads(args.threads)
    scenes = read_all(scenario_files(args.data))[: args.scenes]
    print(f"{args.preset}, {len(scenes)} scenes; medians over targets (shares where said)")
    print(f"{'row':22} {'Ñ_m':>5} {'Ñ_l':>5} {'k':>3} {'map reach':>10} {'nearest map':>12} "
          f"{'LiDAR reach':>12} {'LiDAR→target':>13} {'LiDAR on path':>14} {'s/step':>7}")
    for row in ABLATION_ROWS:
        cfg = _config(args, row)
        samples = [s for scene in scenes for s in scene_samples(scene, cfg.inputs)]
        torch.manual_seed(0)
        goals = torch.randn(3, cfg.decoder.num_goals, 2) * 20
        model = MGTR(cfg, goals).eval()
        reach = token_reach(model, collate(samples, cfg.inputs))
        seconds = _step_seconds(model, cfg, samples, args.steps)

        def median(key, reach=reach):
            values = reach[key][np.isfinite(reach[key])]
            return f"{np.median(values):.1f} m" if len(values) else "-"

        along = reach["lidar_along_path"][np.isfinite(reach["lidar_along_path"])]
        to_target = (f"{reach['lidar_to_target'].mean():.0%}" if cfg.encoder.use_lidar
                     else "-")
        print(f"{row:22} {cfg.inputs.num_map_tokens:>5} "
              f"{cfg.inputs.num_lidar_tokens:>5} {cfg.encoder.num_neighbors:>3} "
              f"{median('map_reach_m'):>10} {median('nearest_map_m'):>12} "
              f"{median('lidar_reach_m'):>12} {to_target:>13} "
              f"{(f'{along.mean():.0%}' if len(along) else '-'):>14} {seconds:7.3f}")


if __name__ == "__main__":
    main()
