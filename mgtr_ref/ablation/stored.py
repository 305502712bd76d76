"""A summary restated from a stored ``results.json``, without the runs: the seed-level
inference of every step recomputed from what the file keeps.

    mgtr-ref ablation report --from book/results/laptop

A file written by this version keeps each step's variance parts (``variance``: s², the shared
and the within-seed scene variance); they are read back as they are. A file written before
seed-level inference kept only each step's per-seed differences, each seed's scene-only 95 %
interval and the interval of the mean: the parts are then recovered from those intervals
(``inference.parts_from_intervals``, a normal approximation of the percentile intervals) and the
file says so. Such a file has no training summaries either, so the failed-run rule cannot be
applied to it; that is said too. ``results.json``, ``results.md`` and ``ablation.png`` (and
``learning_curves.png`` where the file keeps validated curves) are rewritten in place, each
atomically.

Deviations from the paper: none (reporting).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from mgtr_ref.ablation.curves import validated
from mgtr_ref.ablation.inference import VarianceParts, parts_from_intervals, seed_level
from mgtr_ref.ablation.steps import judge

OLD_RULE = ("the runs' training logs were not kept with these results (written before the "
            "rule existed), so no run can be judged by it; the runner keeps them from now on")


def results_path(where) -> Path:
    """``where`` itself if it is a file, else ``where/results.json``; an error names it."""
    path = Path(where)
    path = path / "results.json" if path.is_dir() else path
    if not path.is_file():
        raise ValueError(f"--from {where}: no results.json there (a folder written by "
                         f"'mgtr-ref ablation', or its results.json)")
    return path


def read_results(where) -> dict:
    path = results_path(where)
    try:
        results = json.loads(path.read_text())
        results["differences"], results["row_order"]          # noqa: B018 (checked here)
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not the results.json of 'mgtr-ref ablation' ({exc})") \
            from None
    return results


def _restate_entry(entry: dict, scenes: int) -> str:
    """Recompute one step entry's seed-level inference in place; returns where its variance
    parts came from."""
    if "ci95" in entry:                                     # the format before these fields
        entry["scene_ci95"] = entry.pop("ci95")
        for d in entry["per_seed"]:
            d["scene_ci95"] = d.pop("ci95", None)
    values = [d["value"] for d in entry["per_seed"]]
    if any(v is None for v in values):
        entry.update(variance=None, seed_level=None)
        return ""
    if entry.get("variance"):
        parts = VarianceParts(**entry["variance"])
    else:
        cis = [d["scene_ci95"] for d in entry["per_seed"]]
        if any(c is None for c in cis) or entry["scene_ci95"] is None:
            entry.update(variance=None, seed_level=None)
            return ""
        parts = parts_from_intervals(values, cis, entry["scene_ci95"], scenes)
    entry["variance"] = parts.as_dict()
    entry["seed_level"] = seed_level(values, parts)
    after = entry.get("after_rule")
    if after and after.get("variance"):
        kept = [d["value"] for d in entry["per_seed"] if d["seed"] in after["seeds"]]
        after["seed_level"] = seed_level(kept, VarianceParts(**after["variance"]))
    return parts.source


def restate(results: dict) -> dict:
    """``results`` with every step's seed-level inference recomputed (module docstring)."""
    from mgtr_ref.ablation.records import git_commit

    rows = results["row_order"]
    sources = set()
    for table in (results, *results.get("subsets", {}).values()):
        if not table.get("agents", 1) or "differences" not in table:
            continue
        for row in rows[1:]:
            for entry in table["differences"][row].values():
                sources.add(_restate_entry(entry, table["scenes"]))
        judge(table, rows)
    results.setdefault("failed_run_rule", {"applied": False, "why": OLD_RULE})
    results["meta"]["restated"] = {"date": time.strftime("%Y-%m-%d"),
                                   "git_commit": git_commit(),
                                   "variance_from": " and ".join(sorted(s for s in sources
                                                                        if s))}
    return results


def restate_folder(where, say=print) -> dict:
    """Restate the summary of a results folder (or file) and rewrite its files."""
    from mgtr_ref.ablation.results import write_summary_files

    path = results_path(where)
    results = restate(read_results(path))
    write_summary_files(path.parent, results)
    curves = path.parent / "learning_curves.png"
    say(f"restated {path}, {path.parent / 'results.md'}, {path.parent / 'ablation.png'}"
        + (f", {curves}" if validated(results.get("learning_curves", {})) else ""))
    return results
