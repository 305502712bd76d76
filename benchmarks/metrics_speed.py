"""Speed of our metrics against the official op, on the same 1,000 scenarios x 8 agents.

    python benchmarks/metrics_speed.py [--scenarios 1000] [--agents 8] [--context 0] \\
        [--repeats 3] \\
        [--oracle-python /tmp/womd-oracle-venv/bin/python]

Both sides are timed on the op's own input arrays, excluding start-up (imports, TensorFlow
initialisation) and file reading: ours is ``check_inputs`` + ``compute_motion_metrics``, theirs
is the ``py_metrics_ops.motion_metrics`` call. Prints the best of ``--repeats`` runs each, the
ratio, and the largest difference between the two results. Without the oracle environment
(``shared/tools/womd_oracle/setup.sh``) only our time is printed.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from mgtr_ref.metrics import check_inputs, compute_motion_metrics
from mgtr_ref.metrics.synthetic import random_inputs

ORACLE = Path(__file__).resolve().parents[2] / "shared" / "tools" / "womd_oracle"
_TIMED_OFFICIAL = """
import json, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
from oracle import official_metrics
with np.load(sys.argv[2], allow_pickle=False) as f:
    arrays = {k: f[k] for k in f.files}
official_metrics(arrays)  # warm-up: TensorFlow initialises on the first call
best = float("inf")
for _ in range(int(sys.argv[3])):
    t0 = time.perf_counter()
    result = official_metrics(arrays)
    best = min(best, time.perf_counter() - t0)
print(json.dumps({"seconds": best, "result": result}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", type=int, default=1000)
    ap.add_argument("--agents", type=int, default=8, help="agents to predict per scenario")
    ap.add_argument("--context", type=int, default=0,
                    help="further agents per scenario (ground truth only: overlap candidates)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--oracle-python", default="/tmp/womd-oracle-venv/bin/python")
    args = ap.parse_args()
    arrays = random_inputs(np.random.default_rng(0), args.scenarios, args.agents + args.context,
                           predict=args.agents)
    ours_best = float("inf")
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        ours = compute_motion_metrics(check_inputs(arrays)).official_dict(soft=False)
        ours_best = min(ours_best, time.perf_counter() - t0)
    print(f"{args.scenarios} scenarios x {args.agents} agents to predict (+{args.context} "
          "others), 6 modes, "
          f"{os.cpu_count()} CPU(s)")
    print(f"mgtr_ref.metrics: {ours_best:.3f} s (best of {args.repeats}; soft mAP included)")
    if not Path(args.oracle_python).exists():
        print(f"official op: skipped ({args.oracle_python} not found)")
        return
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "inputs.npz"
        np.savez(path, **arrays)
        out = subprocess.run([args.oracle_python, "-c", _TIMED_OFFICIAL, str(ORACLE), str(path),
                              str(args.repeats)], check=True, capture_output=True, text=True)
    official = json.loads(out.stdout)
    diff = max(abs(ours[m][k] - official["result"][m][k]) for m in ours for k in ours[m])
    print(f"official op:      {official['seconds']:.3f} s (best of {args.repeats})")
    print(f"speed ratio (official / ours): {official['seconds'] / ours_best:.2f}x")
    print(f"largest difference between the two results: {diff:.3g}")


if __name__ == "__main__":
    main()
