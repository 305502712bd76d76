"""Learning curves of a protocol's runs: did each row train to a plateau?

A step of Table III compares two rows after the same number of epochs. If one row is still
learning when the protocol stops and the other is not, the step measures training speed as
much as the idea. So every run of a protocol with ``val_scenes`` is scored on validation towns
(neither train nor test) after every epoch (``mgtr-ref train --val``), and the results keep,
per run and epoch, the mean training loss and the validation mAP, minFDE and miss rate
(read from the run's ``metrics.jsonl``, ``mgtr_ref.run_log``).

``plateau(curve)`` asks whether a run was still improving when it stopped, against the noise
of its own curve: the least-squares slope of validation mAP over the last half of its epochs
(at least 3), and the slope's standard error from the epoch-to-epoch noise, estimated from all
successive differences of the curve (their standard deviation over √2; a trend in the early
epochs inflates it, which makes the test conservative). A run whose late slope exceeds twice
its standard error is flagged *still rising* in ``results.md``, one that falls by as much
*falling*. The flags inform the reader, they remove nothing (the failed-run rule of
``mgtr_ref.ablation.failed_runs`` reads training losses only, fixed before any score).
Validation on a few dozen scenes is noisy: on the ``quick`` protocol's 50 (seed 0, kinematic
anchor, four rows) one epoch's mAP differed from the next by 0.010 in the median from the
second epoch on, while the training loss fell steadily; ``learning_curves.png`` draws every run, one
colour per row, so the reader sees both.

The validation scores choose nothing: every run is tested at its last epoch.

Taught in notebook 11 (``notebooks/11_ablation.ipynb``). Deviations from the paper: the paper
shows no learning curves.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

RISING = 2.0              # a late slope beyond this many standard errors flags a run
VAL_METRICS = ("mAP", "minFDE", "MissRate")


def learning_curve(run_dir) -> list[dict]:
    """One entry per finished epoch of a run: ``epoch``, ``loss`` (mean training loss) and,
    where the run was validated, ``val_mAP``, ``val_minFDE``, ``val_MissRate`` ([] without a
    readable log)."""
    from mgtr_ref.run_log import read_metrics

    try:
        records = [r for r in read_metrics(Path(run_dir)) if r.get("kind") == "epoch"]
    except ValueError:
        return []
    curve = []
    for record in records:
        point = {"epoch": int(record["epoch"]), "loss": record.get("loss", {}).get("total")}
        val = record.get("val") or {}
        point.update({f"val_{name}": val[name] for name in VAL_METRICS if name in val})
        curve.append(point)
    return curve


def validated(curves: dict) -> dict:
    """The curves of ``{run: curve}`` with at least one validated epoch."""
    return {run: c for run, c in curves.items() if any("val_mAP" in p for p in c)}


def plateau(curve: list[dict], key: str = "val_mAP") -> dict | None:
    """The late slope of ``key`` (per epoch, over the last half of the epochs, at least 3), its
    standard error from the curve's epoch-to-epoch noise, and the verdict ``"still rising"``,
    ``"falling"`` or ``"flat"`` (module docstring); None with fewer than 4 validated epochs."""
    values = np.array([p[key] for p in curve if isinstance(p.get(key), (int, float))
                       and math.isfinite(p[key])], dtype=np.float64)
    if len(values) < 4:
        return None
    late = values[-max(3, len(values) // 2):]
    t = np.arange(len(late), dtype=np.float64) - (len(late) - 1) / 2
    slope = float((t * late).sum() / (t * t).sum())
    noise = float(np.std(np.diff(values), ddof=1) / math.sqrt(2))
    se = noise / math.sqrt(float((t * t).sum()))
    verdict = ("still rising" if slope > RISING * se else
               "falling" if slope < -RISING * se else "flat")
    return {"epochs": len(late), "slope": slope, "se": se, "noise": noise,
            "verdict": verdict}


def curves_markdown(curves: dict, titles: dict) -> list[str]:
    """The ``results.md`` section: each run's training loss and validation mAP by epoch."""
    scored = validated(curves)
    if not scored:
        return []
    lines = ["", "## Learning curves (validation towns, after every epoch)", "",
             "Validation mAP after each epoch, and its slope per epoch over the last half of "
             "the epochs ± its standard error from the curve's epoch-to-epoch noise "
             f"(*still rising* or *falling* beyond {RISING:g} standard errors, else flat). The "
             "curves choose nothing: every run is tested at its last epoch. Picture: "
             "`learning_curves.png`.", "",
             "| run | training loss, first → last | validation mAP by epoch | late slope "
             "(mAP per epoch) |", "|---|---|---|---|"]
    for run, curve in scored.items():
        row, _, seed = run.rpartition("-seed")
        losses = [p["loss"] for p in curve if isinstance(p.get("loss"), (int, float))]
        loss = f"{losses[0]:.1f} → {losses[-1]:.1f}" if losses else "–"
        maps = " ".join(f"{p['val_mAP']:.3f}" for p in curve if "val_mAP" in p)
        flat = plateau(curve)
        slope = ("– (fewer than 4 epochs)" if flat is None else
                 f"{flat['slope']:+.4f} ± {flat['se']:.4f} over {flat['epochs']}: "
                 + (f"*{flat['verdict']}*" if flat["verdict"] != "flat" else "flat"))
        lines.append(f"| {titles.get(row, row)}, seed {seed} | {loss} | {maps} | {slope} |")
    return lines


def plot_learning_curves(curves: dict, titles: dict, path) -> Path | None:
    """``learning_curves.png``: training loss and validation mAP by epoch, one colour per row,
    one line per seed; None (nothing drawn) without validated runs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mgtr_ref.utils import save_figure

    scored = validated(curves)
    if not scored:
        return None
    rows = list(dict.fromkeys(run.rpartition("-seed")[0] for run in scored))
    colours = dict(zip(rows, plt.get_cmap("tab10").colors, strict=False))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for run, curve in scored.items():
        row = run.rpartition("-seed")[0]
        for ax, key in zip(axes, ("loss", "val_mAP"), strict=True):
            points = [(p["epoch"], p[key]) for p in curve
                      if isinstance(p.get(key), (int, float))]
            if points:
                ax.plot(*zip(*points, strict=True), "o-", color=colours[row], ms=3, lw=1.2,
                        alpha=0.8)
    for row in rows:
        axes[1].plot([], [], "o-", color=colours[row], label=titles.get(row, row))
    axes[0].set(xlabel="epoch", ylabel="mean training loss", title="training loss")
    axes[1].set(xlabel="epoch", ylabel="average mAP",
                title="validation mAP (towns that neither train nor test)")
    axes[1].legend(fontsize=8, title="row (one line per seed)", title_fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return Path(path)
