"""Where a training step's time goes: the top operators of ``torch.profiler`` and the time of
each part of the model, forward + backward, for one preset and precision.

    python benchmarks/train_profile.py [--preset laptop] [--precision fp32] [--steps 2]
                                       [--top 20] [--shapes]

Batches of the preset's batch size are drawn from the sample town's scenes (a new one each
step), and after 2 warm-up steps ``--steps`` AdamW steps are profiled, in the determinism
``train`` runs with. Printed:

* the step's median time and the top ``--top`` operators by self CPU time, with their share of
  the profiled time (``--shapes``: grouped by input shapes, which tells which layer an ``mm``
  belongs to);
* each part alone, forward + backward of a sum of its outputs, the others' inputs fixed: the
  token encoders (Eqs. 1-2), the kNN search, the local-attention layers (Eq. 3), the future
  state enhancement and the decoder. The parts add up to about the whole loss's forward and
  backward (the loss and the optimiser step are the rest).

Run it alone: another process on the same cores slows every figure several-fold.
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from torch.profiler import ProfilerActivity, profile
from train_setup import TrainingBench

from mgtr_ref.inputs.agent_polylines import VELOCITY
from mgtr_ref.model.encoder import EncoderOutput
from mgtr_ref.model.local_attention import knn, neighbour_mask
from mgtr_ref.model.mgtr import MGTR, PRESETS
from mgtr_ref.model.positional_encoding import sine_encoding
from mgtr_ref.runtime import deterministic

TOWN = Path(__file__).resolve().parents[1] / "data_samples/town/samples.tfrecord-00000-of-00001"


def median_ms(fn, batches, repeat: int = 4) -> float:
    """Median wall time of ``fn(batch)`` over ``repeat`` batches, after one warm-up call."""
    fn(batches[0])
    times = []
    for i in range(repeat):
        start = time.perf_counter()
        fn(batches[(i + 1) % len(batches)])
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1000


def parts(model: MGTR, cast, batches) -> dict[str, float]:
    """Milliseconds of forward + backward of each part of the model (module docstring)."""
    enc = model.encoder
    fixed = {}
    for b in batches:                       # each part's inputs, computed once without grad
        with torch.no_grad(), cast:
            x, pos, mask = enc.tokens(b)
        index, valid = knn(pos, mask, enc.config.num_neighbors, enc.config.attention_chunk)
        fixed[id(b)] = (x.float(), pos, mask, index, valid,
                        sine_encoding(pos[..., :2], x.shape[-1]))

    def tokens(b):
        with cast:
            x, _, _ = enc.tokens(b)
        x.float().sum().backward()

    def search(b):
        _, pos, mask, *_ = fixed[id(b)]
        index, valid = knn(pos, mask, enc.config.num_neighbors, enc.config.attention_chunk)
        neighbour_mask(index, valid, pos.shape[1])

    def layers(b):
        x, _, mask, index, valid, pe = fixed[id(b)]
        x = x.clone().requires_grad_()
        allowed = neighbour_mask(index, valid, x.shape[1])
        with cast:
            y = x
            for layer in enc.layers:
                y = layer(y, pe, index, valid, mask, enc.config.attention_chunk, allowed)
        y.float().sum().backward()

    def future(b):
        x, *_ = fixed[id(b)]
        agents = x[:, :b.agent_features.shape[1]].clone().requires_grad_()
        with cast:
            tokens, states = enc.future(agents, b.agent_positions, b.agent_token_mask)
        (tokens.float().sum() + states.float().sum()).backward()

    def decoder(b):
        x, pos, mask, *_ = fixed[id(b)]
        x = x.clone().requires_grad_()
        a = b.agent_features.shape[1]
        out = EncoderOutput(x, pos, mask, x[:, :a] * 1.0, None, a, b.map_points.shape[1])
        with cast:
            dec = model.decoder(out, b.agent_types[:, 0], b.agent_features[:, 0, -1, VELOCITY])
        sum(t.float().sum() for t in dec.trajectories + dec.logits).backward()

    return {name: median_ms(fn, batches) for name, fn in
            (("token encoders", tokens), ("kNN search", search),
             ("local-attention layers", layers), ("future state enhancement", future),
             ("decoder", decoder))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="laptop", choices=sorted(PRESETS))
    ap.add_argument("--precision", default="fp32", choices=["fp32", "bf16"])
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--top", type=int, default=20)
    ap.add_argument("--shapes", action="store_true", help="group operators by input shapes")
    args = ap.parse_args()
    bench = TrainingBench(TOWN, args.preset, args.precision)
    cfg, model, step = bench.cfg, bench.model, bench.step
    draw = np.random.default_rng(0)
    batches = [bench.batch(draw) for _ in range(args.steps + 5)]

    print(f"{args.preset} {args.precision}, batch {cfg.train.batch_size}, "
          f"{torch.get_num_threads()} threads, torch {torch.__version__}")
    with deterministic():
        print(f"training step: {median_ms(step, batches[:5]):.0f} ms (median)")
        with profile(activities=[ProfilerActivity.CPU], record_shapes=args.shapes) as prof:
            for batch in batches[5:]:
                step(batch)
        for name, ms in parts(model, bench.cast, batches[:5]).items():
            print(f"  {name:<26} {ms:7.1f} ms forward + backward")
    events = prof.key_averages(group_by_input_shape=args.shapes)
    total = sum(e.self_cpu_time_total for e in events)
    print(f"top {args.top} operators by self CPU time ({args.steps} steps profiled):")
    for e in sorted(events, key=lambda e: -e.self_cpu_time_total)[:args.top]:
        shapes = f"  {e.input_shapes}"[:70] if args.shapes else ""
        print(f"  {e.key[:44]:<44} {e.self_cpu_time_total / total:6.1%} "
              f"{e.self_cpu_time_total / 1000 / args.steps:8.1f} ms/step "
              f"{e.count // args.steps:6d} calls/step{shapes}")


if __name__ == "__main__":
    main()
