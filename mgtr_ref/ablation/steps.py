"""One entry per step of Table III and metric: per-seed differences, seed-level inference
after the failed-run rule and with every run, Holm's adjustment over the reported family,
and a verdict.

An entry of ``results["differences"][row][key]`` (``key`` = ``"<metric>/<type or
average>"``) holds

* ``per_seed``: each seed's paired difference and its scene-only 95 % interval;
* ``mean`` and ``scene_ci95``: their mean over seeds and the 95 % scenario-bootstrap interval
  of that mean with the seeds held fixed (the test scenes' noise only: **not** evidence that
  the step is real, since another set of seeds would move it);
* ``variance`` and ``seed_level``: the variance parts and the seed-level inference of
  ``mgtr_ref.ablation.inference`` over every run;
* ``after_rule`` (only where the failed-run rule of ``mgtr_ref.ablation.failed_runs`` left a
  run out somewhere in the table): the same over the seeds whose runs passed.

The **family** adjusted together (Holm) is, per set of test scenes (all of them, or one
subset), every step on the five reported columns ``FAMILY``; the verdict of each of those
follows from the adjusted p and the MDE (``inference.verdict``). The primary analysis is the
one after the rule when the rule left something out, else the one over every run.

Deviations from the paper: none (the paper reports one run per row).
"""
from __future__ import annotations

import numpy as np

from mgtr_ref.ablation.inference import holm, seed_level, variance_parts, verdict

FAMILY = ("mAP/average", "mAP/pedestrian", "SoftmAP/average", "minFDE/average",
          "MissRate/average")
HIGHER_IS_BETTER = {"mAP": True, "SoftmAP": True, "minADE": False, "minFDE": False,
                    "MissRate": False}


def analyse(values, draws, seeds, scenes: int, kept=None) -> dict:
    """``variance`` and ``seed_level`` of the per-seed differences ``values`` (one per seed of
    ``seeds``) on ``scenes`` test scenes, from their scenario-bootstrap draws ``draws``
    (D, n); with ``kept`` (a list of seeds) ``after_rule`` as well. Non-finite values (a type
    without agents) give ``None``."""
    values = np.asarray(values, np.float64)                              # (n,)
    if not np.isfinite(values).all():
        empty = {"variance": None, "seed_level": None}
        return {**empty, **({"after_rule": {"seeds": kept, **empty}} if kept is not None
                            else {})}
    parts = variance_parts(values, draws, scenes)
    out = {"variance": parts.as_dict(), "seed_level": seed_level(values, parts)}
    if kept is not None:
        idx = np.array([i for i, s in enumerate(seeds) if s in kept], np.int64)
        if len(idx):
            part = variance_parts(values[idx], draws[:, idx], scenes)       # (D, n') draws
            out["after_rule"] = {"seeds": list(kept), "variance": part.as_dict(),
                                 "seed_level": seed_level(values[idx], part)}
        else:
            out["after_rule"] = {"seeds": [], "variance": None, "seed_level": None}
    return out


def primary(entry: dict) -> dict | None:
    """The primary analysis of an entry: after the failed-run rule where the table has one,
    else over every run."""
    if "after_rule" in entry:
        return entry["after_rule"]["seed_level"]
    return entry.get("seed_level")


def judge(table: dict, rows) -> None:
    """Holm-adjust each family of ``table["differences"]`` (module docstring) and write
    ``p_holm`` and ``verdict`` into every analysis of its members, in place."""
    steps = list(rows)[1:]
    pickers = [lambda e: e.get("seed_level"),
               lambda e: (e.get("after_rule") or {}).get("seed_level")]
    for pick in pickers:
        family = {(row, key): pick(table["differences"][row][key]) for row in steps
                  for key in FAMILY}
        if all(a is None for a in family.values()):
            continue
        adjusted = holm({k: (a or {}).get("p") for k, a in family.items()})
        for (row, key), analysis in family.items():
            if analysis is None:
                continue
            metric = key.split("/")[0]
            analysis["p_holm"] = adjusted[(row, key)]
            analysis["verdict"] = verdict(analysis, HIGHER_IS_BETTER[metric],
                                          adjusted[(row, key)], 4 if "mAP" in metric else 3)
