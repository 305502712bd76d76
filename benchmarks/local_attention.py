"""Local (k-nearest) versus dense self-attention: time and peak memory at realistic token counts.

    python benchmarks/local_attention.py [--tokens 1000 2000] [--k 32] [--d 256] [--layers 6]

The encoder's attention stack at the paper's sizes (6 layers, d = 256, 8 heads, FFN 1024,
k = 32) on one scene whose tokens lie in a 200 m x 200 m square, on the CPU: local attention
with its kNN search (done once, as in the encoder) against the same layers computed densely
(``dense_attention``, global masked attention, the same weights). Each configuration runs in a
fresh process; memory is the rise of the process's peak resident set from just before the
first call, time the best of ``--repeats``. "forward" is inference (no gradients), "train" a
forward and backward pass.
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import torch

from mgtr_ref.model.local_attention import LocalAttentionLayer, dense_attention, knn
from mgtr_ref.model.positional_encoding import sine_encoding


def _measure(kind: str, mode: str, n: int, k: int, d: int, repeats: int,
             layers_count: int) -> dict:
    torch.manual_seed(0)
    layers = [LocalAttentionLayer(d, 8, 4 * d, 0.0) for _ in range(layers_count)]
    x = torch.randn(1, n, d, requires_grad=mode == "train")
    pos = torch.rand(1, n, 3) * torch.tensor([200.0, 200.0, 3.0])
    mask = torch.ones(1, n, dtype=torch.bool)
    pe = sine_encoding(pos[..., :2], d)

    def run():
        with torch.set_grad_enabled(mode == "train"):
            out = x
            if kind == "local":
                index, valid = knn(pos, mask, k)                      # κ once, as the encoder
                for layer in layers:
                    out = layer(out, pe, index, valid, mask)
            else:
                for layer in layers:
                    out = dense_attention(layer, out, pe, mask)
            if mode == "train":
                out.square().mean().backward()

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    run()  # warm-up (its peak counts too)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - t0)
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {"seconds": best, "peak_mib": (after - before) / 1024}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tokens", type=int, nargs="+", default=[1000, 2000])
    ap.add_argument("--k", type=int, default=32)
    ap.add_argument("--d", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--layers", type=int, default=6)
    ap.add_argument("--one", nargs=3, help=argparse.SUPPRESS)  # kind mode n: child process
    args = ap.parse_args()
    if args.one:
        kind, mode, n = args.one
        print(json.dumps(_measure(kind, mode, int(n), args.k, args.d, args.repeats,
                                  args.layers)))
        return
    print(f"{args.layers} layers, d={args.d}, 8 heads, k={args.k}, "
          f"{torch.get_num_threads()} threads")
    print(f"{'N':>6} {'mode':>8} {'local s':>9} {'dense s':>9} {'local MiB':>10} {'dense MiB':>10}")
    for n in args.tokens:
        for mode in ("forward", "train"):
            res = {}
            for kind in ("local", "dense"):
                out = subprocess.run([sys.executable, __file__, "--one", kind, mode, str(n),
                                      "--k", str(args.k), "--d", str(args.d), "--repeats",
                                      str(args.repeats), "--layers", str(args.layers)],
                                     check=True, capture_output=True,
                                     text=True)
                res[kind] = json.loads(out.stdout)
            loc, den = res["local"], res["dense"]
            print(f"{n:>6} {mode:>8} {loc['seconds']:>9.3f} {den['seconds']:>9.3f}"
                  f" {loc['peak_mib']:>10.1f} {den['peak_mib']:>10.1f}")


if __name__ == "__main__":
    main()
