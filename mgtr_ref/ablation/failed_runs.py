"""The failed-run rule of Table III, fixed before any test number is seen.

A seed that trains badly moves a step by more than the paper's effects (on the committed
``laptop`` results, one baseline seed at 0.192 average mAP against 0.24 for the others made the
map step +0.038 on that seed and +0.002 on the two others). Whether such a run is left out must
not depend on its test score, or the exclusion selects the answer. So the rule reads only what
training itself logged (``metrics.jsonl`` of the run, ``mgtr_ref.run_log``), never the test or
validation split, and it is the same for every row:

A run **fails** when

1. its log has fewer epoch records than the protocol's epochs (it did not finish), or
2. its last epoch's mean training loss is missing or not finite, or
3. its training loss did not fall: the last epoch's mean is not below the first's (with at
   least 2 epochs), or
4. its row has at least ``MIN_SEEDS_FOR_OUTLIER`` = 3 runs and the run's last-epoch loss is more
   than ``LOSS_MARGIN`` = 5 % above the median of that row's last-epoch losses.

A failed run takes its seed out of both steps it belongs to (a step pairs two rows by seed).
Results are reported both after the rule (the primary analysis) and with every run (the
sensitivity analysis), and ``results.json`` lists each failed run with its reason. Results
written before the runs' training summaries were kept cannot apply the rule: they say so.

Taught in notebook 11 (``notebooks/11_ablation.ipynb``). Deviations from the paper: none (the
paper reports one run per row).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

LOSS_MARGIN = 0.05           # a run's last-epoch loss this far above its row's median fails
MIN_SEEDS_FOR_OUTLIER = 3    # runs a row needs before its median says what a normal run is

RULE = ("a run fails when it did not finish its epochs, its last-epoch training loss is not "
        "finite or not below its first epoch's, or (rows with >= 3 runs) that loss is more than "
        "5 % above its row's median; the rule reads training logs only, never test scores")


def training_summary(run_dir) -> dict:
    """The training-side signals of one run: epoch records, first and last epoch's mean
    training loss (``None`` where the log is missing or unreadable)."""
    from mgtr_ref.run_log import read_metrics

    try:
        records = [r for r in read_metrics(Path(run_dir)) if r.get("kind") == "epoch"]
    except ValueError:
        records = []
    losses = [r["loss"].get("total") for r in records]
    return {"epochs": len(records), "first_loss": losses[0] if losses else None,
            "last_loss": losses[-1] if losses else None}


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value)


def failed_runs(summaries: dict, epochs: int) -> dict:
    """``{(row, seed): reason}`` for the runs of ``summaries`` (``{(row, seed):
    training_summary}``) that fail the rule (module docstring) for a protocol of ``epochs``."""
    failed = {}
    for run, s in summaries.items():
        if s["epochs"] < epochs:
            failed[run] = f"finished {s['epochs']} of {epochs} epochs"
        elif not _finite(s["last_loss"]):
            failed[run] = "last-epoch training loss not finite"
        elif epochs >= 2 and _finite(s["first_loss"]) and s["last_loss"] >= s["first_loss"]:
            failed[run] = (f"training loss did not fall ({s['first_loss']:.2f} in epoch 1, "
                           f"{s['last_loss']:.2f} in the last)")
    for row in {r for r, _ in summaries}:
        losses = {seed: s["last_loss"] for (r, seed), s in summaries.items()
                  if r == row and _finite(s["last_loss"])}
        if len(losses) < MIN_SEEDS_FOR_OUTLIER:
            continue
        median = float(np.median(list(losses.values())))
        for seed, loss in losses.items():
            if (row, seed) not in failed and loss > (1 + LOSS_MARGIN) * median:
                failed[(row, seed)] = (f"last-epoch training loss {loss:.2f}, more than "
                                       f"{LOSS_MARGIN:.0%} above its row's median {median:.2f}")
    return failed


def kept_seeds(seeds, failed: dict, row: str, previous: str) -> list:
    """The seeds of a step (``previous`` -> ``row``) whose two runs both pass the rule."""
    return [s for s in seeds if (row, s) not in failed and (previous, s) not in failed]
