"""Table III from the scored runs: means over seeds, each step's paired differences with
seed-level inference, the LiDAR subsets, the learning curves (``mgtr_ref.ablation.curves``),
and the committed ``results.json``, ``results.md``, ``ablation.png``, ``learning_curves.png``.

For every row and metric (mAP, soft mAP, minADE, minFDE, miss rate; averaged over the nine
type x horizon values and per type, as the paper lays them out) the mean and the standard
deviation over seeds (``ddof = 1``; 0 with one seed). For every row after the first, its
difference from the previous row, paired by seed, as an entry of ``mgtr_ref.ablation.steps``:
the per-seed differences, their scene-only bootstrap intervals (``mgtr_ref.metrics.bootstrap``:
the test scenes redrawn, the same draws for every run), and the seed-level inference of
``mgtr_ref.ablation.inference`` (an interval holding the training noise of the seeds *and*
the test scenes' noise, p-values, Holm's adjustment, the minimum detectable effect, a
verdict), after the failed-run rule of ``mgtr_ref.ablation.failed_runs`` and with every run.
The same tables on the two subsets of ``mgtr_ref.ablation.subsets``. ``results.json`` keeps
the variance parts of every step, so that a summary, the planner (``mgtr_ref.ablation.plan``)
and a reader can recompute every number without the runs.

Taught in notebook 11 (``notebooks/11_ablation.ipynb``).

Deviations from the paper: see ``mgtr_ref.ablation.protocol``.
"""
from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from mgtr_ref.ablation.curves import learning_curve, plot_learning_curves
from mgtr_ref.ablation.failed_runs import RULE, failed_runs, kept_seeds, training_summary
from mgtr_ref.ablation.protocol import PAPER_TABLE_III, ROW_TITLES, Protocol
from mgtr_ref.ablation.records import (elapsed_seconds, first_scenarios, git_commit,
                                       read_timings)
from mgtr_ref.ablation.steps import HIGHER_IS_BETTER, analyse, judge
from mgtr_ref.ablation.subsets import SUBSETS, restrict, subset_tracks
from mgtr_ref.metrics.bootstrap import check_paired, group_weights, scenario_draws
from mgtr_ref.metrics.config import REPORTED_TYPES
from mgtr_ref.metrics.evaluate import scenario_inputs
from mgtr_ref.metrics.motion_metrics import aggregate, group_statistics

METRICS = tuple(HIGHER_IS_BETTER)    # mAP, SoftmAP, minADE, minFDE, MissRate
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


def _table(evaluated: dict, rows, seeds, draws, failed: dict | None = None) -> dict:
    """Means over seeds and one ``mgtr_ref.ablation.steps`` entry per step and metric, for
    one set of scenes. ``evaluated[(row, seed)]`` = (values, stats); ``evaluated[BASELINE]``
    likewise; ``failed``: the failed-run rule's verdicts (``None``: not applied)."""
    keys = [f"{m}/{t}" for m in METRICS for t in ("average", *TYPES)]
    boot = {run: _draw_values(stats, draws) for run, (_, stats) in evaluated.items()}
    scenes = draws.shape[1]
    out = {"baseline": evaluated[BASELINE][0], "rows": {}, "differences": {}}
    for row in rows:
        out["rows"][row] = {k: _mean_std([evaluated[(row, s)][0][k.split("/")[0]]
                                          [k.split("/")[1]] for s in seeds]) for k in keys}
    excluded = bool(failed) and any((r, s) in failed for r in rows for s in seeds)
    for previous, row in zip(rows[:-1], rows[1:], strict=True):
        kept = kept_seeds(seeds, failed, row, previous) if excluded else None
        diffs = {}
        for k in keys:
            m, t = k.split("/")
            values = [evaluated[(row, s)][0][m][t] - evaluated[(previous, s)][0][m][t]
                      for s in seeds]
            paired = np.stack([boot[(row, s)][k] - boot[(previous, s)][k] for s in seeds],
                              axis=1)                                      # (D, n)
            per_seed = [{"seed": s, "value": v, "scene_ci95": _interval(paired[:, i])}
                        for i, (s, v) in enumerate(zip(seeds, values, strict=True))]
            diffs[k] = {"mean": float(np.mean(values)),
                        "scene_ci95": _interval(paired.mean(axis=1)), "per_seed": per_seed,
                        **analyse(values, paired, seeds, scenes, kept)}
        out["differences"][row] = diffs
    judge(out, rows)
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
    training = {(row, s): training_summary(out / "runs" / f"{row}-seed{s}") for row in rows
                for s in seeds}
    failed = failed_runs(training, protocol.epochs)
    for (row, s), why in sorted(failed.items()):
        say(f"failed-run rule: {row}, seed {s}: {why}")
    draws = scenario_draws(len(scenarios), protocol.bootstrap_draws, seed=0)
    say(f"bootstrap: {protocol.bootstrap_draws} draws of {len(scenarios)} test scenes")
    result = {"scenes": len(scenarios),
              "agents": int(sum(len(s.tracks_to_predict) for s in scenarios)),
              "failed_run_rule": {"applied": True, "rule": RULE,
                                  "failed": [{"row": r, "seed": s, "why": why}
                                             for (r, s), why in sorted(failed.items())]},
              "training": {f"{r}-seed{s}": v for (r, s), v in training.items()},
              "learning_curves": {f"{r}-seed{s}": learning_curve(out / "runs" / f"{r}-seed{s}")
                                  for r in rows for s in seeds},
              **_table(_evaluate(runs, scenarios), list(rows), seeds, draws, failed)}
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
            **_table(_evaluate(runs, chosen), list(rows), seeds, sub_draws, failed)}
    return result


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
    """Summarise and write ``results.json``, ``results.md``, ``ablation.png`` and
    ``learning_curves.png`` (``write_summary_files``) in ``out``."""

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
                        "wall_minutes": round((elapsed_seconds(out) or seconds) / 60, 1),
                        "step_minutes": round(seconds / 60, 1)},
               "paper": PAPER_TABLE_III, "titles": ROW_TITLES,
               **summarise(out, protocol, rows, scenarios, say)}
    results = write_summary_files(out, results)
    say(f"wrote {out / 'results.json'}, {out / 'results.md'}, {out / 'ablation.png'}")
    return results


def write_summary_files(out: Path, results: dict) -> dict:
    """``results.json``, ``results.md``, ``ablation.png`` and, where the runs were validated,
    ``learning_curves.png`` of ``results`` in ``out``, each written atomically (the pictures to
    a temporary name first); returns the strict-JSON results."""
    from mgtr_ref.ablation.report import plot_results, results_markdown
    from mgtr_ref.utils import atomic_file

    results = _clean(results)
    text = json.dumps(results, indent=1, allow_nan=False) + "\n"
    markdown = results_markdown(results)
    picture = out / ".ablation.part.png"
    plot_results(results, picture)
    curves = plot_learning_curves(results.get("learning_curves", {}), results["titles"],
                                  out / ".learning_curves.part.png")
    with atomic_file(out / "results.json") as fh:
        fh.write(text.encode())
    with atomic_file(out / "results.md") as fh:
        fh.write(markdown.encode())
    os.replace(picture, out / "ablation.png")
    if curves is not None:
        os.replace(curves, out / "learning_curves.png")
    return results
