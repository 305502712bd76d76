"""Table III from the scored runs: means over seeds, paired differences with bootstrap
intervals, the LiDAR subsets, and the committed ``results.json``, ``results.md``,
``ablation.png``.

For every row and metric (mAP, soft mAP, minADE, minFDE, miss rate; averaged over the nine
type x horizon values and per type, as the paper lays them out) the mean and the standard
deviation over seeds (``ddof = 1``; 0 with one seed). For every row after the first, its
difference from the previous row: per seed, and averaged over seeds, each with a 95 % scenario
bootstrap interval (``mgtr_ref.metrics.bootstrap``: the test scenes are redrawn, the same
draws for every run, so the interval is that of the paired difference). A difference whose
interval excludes 0 *and* exceeds the seeds' spread is a measured effect; the others are not.
The same tables on the two subsets of ``mgtr_ref.ablation.subsets``.

Taught in notebook 11 (``notebooks/11_ablation.ipynb``).

Deviations from the paper: see ``mgtr_ref.ablation.protocol``.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from mgtr_ref.ablation.protocol import PAPER_TABLE_III, ROW_TITLES, Protocol
from mgtr_ref.ablation.subsets import SUBSETS, restrict, subset_tracks
from mgtr_ref.metrics.bootstrap import check_paired, group_weights, scenario_draws
from mgtr_ref.metrics.config import REPORTED_TYPES
from mgtr_ref.metrics.evaluate import scenario_inputs
from mgtr_ref.metrics.motion_metrics import aggregate, group_statistics

METRICS = ("mAP", "SoftmAP", "minADE", "minFDE", "MissRate")
HIGHER_IS_BETTER = {"mAP": True, "SoftmAP": True, "minADE": False, "minFDE": False,
                    "MissRate": False}
TYPES = tuple(name.lower() for name in REPORTED_TYPES)   # vehicle, pedestrian, cyclist
BASELINE = "constant_velocity"


def _values(metrics) -> dict:
    """{metric: {"average": v, "vehicle": v, ...}} (NaN for a type without agents)."""
    return {m: {"average": metrics.average(m),
                **{t: float(v) for t, v in zip(TYPES, metrics.per_type(m), strict=True)}}
            for m in METRICS}


def _draw_values(stats, draws: np.ndarray) -> dict[str, np.ndarray]:
    """{"<metric>/<type or average>": (D,) the value in each bootstrap draw}."""
    out: dict[str, list] = {}
    for counts in draws:
        values = _values(aggregate(stats, group_weights(stats, counts)))
        for m, by in values.items():
            for t, v in by.items():
                out.setdefault(f"{m}/{t}", []).append(v)
    return {k: np.array(v) for k, v in out.items()}


def _mean_std(values: list[float]) -> dict:
    v = np.array(values, np.float64)
    finite = v[np.isfinite(v)]
    return {"mean": float(finite.mean()) if len(finite) else None,
            "std": float(finite.std(ddof=1)) if len(finite) > 1 else 0.0,
            "values": [None if not np.isfinite(x) else float(x) for x in v]}


def _interval(samples: np.ndarray) -> list | None:
    samples = samples[np.isfinite(samples)]
    if not len(samples):
        return None
    return [float(x) for x in np.percentile(samples, [2.5, 97.5])]


def _table(evaluated: dict, rows, seeds, draws) -> dict:
    """Means over seeds and paired differences for one set of scenes. ``evaluated[(row,
    seed)]`` = (values, stats); ``evaluated[BASELINE]`` likewise."""
    keys = [f"{m}/{t}" for m in METRICS for t in ("average", *TYPES)]
    boot = {run: _draw_values(stats, draws) for run, (_, stats) in evaluated.items()}
    out = {"baseline": evaluated[BASELINE][0], "rows": {}, "differences": {}}
    for row in rows:
        out["rows"][row] = {k: _mean_std([evaluated[(row, s)][0][k.split("/")[0]]
                                          [k.split("/")[1]] for s in seeds]) for k in keys}
    for previous, row in zip(rows[:-1], rows[1:], strict=True):
        diffs = {}
        for k in keys:
            m, t = k.split("/")
            per_seed = [{"seed": s, "value": evaluated[(row, s)][0][m][t]
                         - evaluated[(previous, s)][0][m][t],
                         "ci95": _interval(boot[(row, s)][k] - boot[(previous, s)][k])}
                        for s in seeds]
            mean_draws = np.mean([boot[(row, s)][k] - boot[(previous, s)][k] for s in seeds],
                                 axis=0)
            diffs[k] = {"mean": float(np.mean([d["value"] for d in per_seed])),
                        "ci95": _interval(mean_draws), "per_seed": per_seed}
        out["differences"][row] = diffs
    return out


def _evaluate(runs: dict, scenarios) -> dict:
    """{run: (values, group statistics)} on these scenes; the statistics paired."""
    out = {}
    for run, predictions in runs.items():
        inputs = scenario_inputs(scenarios, predictions.of_scenarios(scenarios))
        stats = group_statistics(inputs)
        out[run] = (_values(aggregate(stats)), stats)
    first = next(iter(out.values()))[1]
    for _, stats in out.values():
        check_paired(first, stats)
    return out


def summarise(out: Path, protocol: Protocol, rows, scenarios, say=print) -> dict:
    """The results of the scored runs in ``out`` (module docstring)."""
    from mgtr_ref.predictions import Predictions

    seeds = list(protocol.seeds)
    runs = {(row, s): Predictions.load(out / "runs" / f"{row}-seed{s}" / "test_predictions.npz")
            for row in rows for s in seeds}
    runs[BASELINE] = Predictions.load(out / "runs" / BASELINE / "test_predictions.npz")
    draws = scenario_draws(len(scenarios), protocol.bootstrap_draws, seed=0)
    say(f"bootstrap: {protocol.bootstrap_draws} draws of {len(scenarios)} test scenes")
    result = {"scenes": len(scenarios),
              "agents": int(sum(len(s.tracks_to_predict) for s in scenarios)),
              **_table(_evaluate(runs, scenarios), list(rows), seeds, draws)}
    tracks = [subset_tracks(s) for s in scenarios]
    result["subsets"] = {}
    for name in SUBSETS:
        chosen = restrict(scenarios, tracks, name)
        if not chosen:
            result["subsets"][name] = {"scenes": 0, "agents": 0}
            continue
        sub_draws = scenario_draws(len(chosen), protocol.bootstrap_draws, seed=1)
        result["subsets"][name] = {
            "scenes": len(chosen), "agents": int(sum(len(s.tracks_to_predict) for s in chosen)),
            **_table(_evaluate(runs, chosen), list(rows), seeds, sub_draws)}
    return result


def git_commit() -> str:
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--",
                                "mgtr_ref"], capture_output=True, text=True, timeout=10
                               ).stdout.strip()
        return head + ("+uncommitted" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict:
    import torch

    from mgtr_ref.runtime import available_cores

    return {"cpu": _cpu_model(), "cores": available_cores(), "torch": torch.__version__,
            "python": platform.python_version(),
            "gpu": torch.cuda.get_device_name() if torch.cuda.is_available() else None}


def _clean(value):
    """NaN (a type without agents) as null, tuples as lists: strict JSON."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def write_results(out: Path, protocol: Protocol, rows, test_files, scenarios=None,
                  say=print, command: str | None = None) -> dict:
    """Summarise and write ``results.json``, ``results.md`` and ``ablation.png`` in ``out``."""
    from mgtr_ref.ablation.report import plot_results, results_markdown
    from mgtr_ref.ablation.runner import first_scenarios, read_timings
    from mgtr_ref.utils import atomic_file

    if scenarios is None:
        scenarios = first_scenarios(test_files, protocol.test_scenes)
    seconds, commits = read_timings(out)
    results = {"protocol": {**protocol.fixed(), "seeds": list(protocol.seeds)},
               "row_order": list(rows),
               "meta": {"command": command or " ".join(["mgtr-ref", *sys.argv[1:]]),
                        "git_commit": git_commit(), "step_commits": commits,
                        "date": time.strftime("%Y-%m-%d"),
                        **machine(), "precision": protocol.precision,
                        "threads": int(os.environ.get("OMP_NUM_THREADS", 0)) or None,
                        "wall_minutes": round(seconds / 60, 1)},
               "paper": PAPER_TABLE_III, "titles": ROW_TITLES,
               **summarise(out, protocol, rows, scenarios, say)}
    results = _clean(results)
    with atomic_file(out / "results.json") as fh:
        fh.write((json.dumps(results, indent=1, allow_nan=False) + "\n").encode())
    with atomic_file(out / "results.md") as fh:
        fh.write(results_markdown(results).encode())
    plot_results(results, out / "ablation.png")
    say(f"wrote {out / 'results.json'}, {out / 'results.md'}, {out / 'ablation.png'}")
    return results
