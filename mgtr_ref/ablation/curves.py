"""Learning curves of a protocol's runs: did each row train to a plateau?

A step of Table III compares two rows after the same number of epochs. If one row is still
learning when the protocol stops and the other is not, the step measures training speed as
much as the idea. So every run of a protocol with ``val_scenes`` is scored on validation towns
(neither train nor test) after every epoch (``mgtr-ref train --val``), and the results keep,
per run and epoch, the mean training loss and the validation mAP, minFDE and miss rate
(read from the run's ``metrics.jsonl``, ``mgtr_ref.run_log``).

``plateau(curve)`` says how much of a run's validation gain came in its last epoch:
``last_gain / total_gain``, the change of validation mAP in the last epoch over its change
since the first. A run whose last epoch brought more than ``STILL_LEARNING`` = 25 % of its
gain (with at least 3 epochs) is flagged *still learning* in ``results.md``; the flag informs
the reader, it removes nothing (the failed-run rule of ``mgtr_ref.ablation.failed_runs``
reads training losses only, fixed before any score). A hundred validation scenes make one
epoch's mAP noisy, so read the flag with the curve beside it: ``learning_curves.png`` draws
every run, one colour per row.

The validation scores choose nothing: every run is tested at its last epoch.

Taught in notebook 11 (``notebooks/11_ablation.ipynb``). Deviations from the paper: the paper
shows no learning curves.
"""
from __future__ import annotations

import math
from pathlib import Path

STILL_LEARNING = 0.25      # share of a run's validation gain in its last epoch that flags it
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


def plateau(curve: list[dict], key: str = "val_mAP") -> dict | None:
    """The last epoch's change of ``key``, its change since the first epoch, their ratio and
    whether the run is still learning (module docstring); None without 2 validated epochs."""
    values = [p[key] for p in curve if isinstance(p.get(key), (int, float))
              and math.isfinite(p[key])]
    if len(values) < 2:
        return None
    last, total = values[-1] - values[-2], values[-1] - values[0]
    share = last / total if total > 0 else None
    return {"last_gain": last, "total_gain": total, "share": share,
            "still_learning": len(values) >= 3 and total > 0 and last > STILL_LEARNING * total}


def curves_markdown(curves: dict, titles: dict) -> list[str]:
    """The ``results.md`` section: each run's training loss and validation mAP by epoch."""
    validated = {run: c for run, c in curves.items() if any("val_mAP" in p for p in c)}
    if not validated:
        return []
    lines = ["", "## Learning curves (validation towns, after every epoch)", "",
             "Validation mAP after each epoch; the last epoch's share of the run's gain "
             f"(*still learning* above {STILL_LEARNING:.0%}). The curves choose nothing: every "
             "run is tested at its last epoch. Picture: `learning_curves.png`.", "",
             "| run | training loss, first → last | validation mAP by epoch | last epoch's "
             "share of the gain |", "|---|---|---|---|"]
    for run, curve in validated.items():
        row, _, seed = run.rpartition("-seed")
        losses = [p["loss"] for p in curve if isinstance(p.get("loss"), (int, float))]
        loss = f"{losses[0]:.1f} → {losses[-1]:.1f}" if losses else "–"
        maps = " ".join(f"{p['val_mAP']:.3f}" for p in curve if "val_mAP" in p)
        flat = plateau(curve)
        share = ("–" if flat is None or flat["share"] is None else
                 f"{flat['share']:.0%}" + (" *still learning*" if flat["still_learning"] else ""))
        lines.append(f"| {titles.get(row, row)}, seed {seed} | {loss} | {maps} | {share} |")
    return lines


def plot_learning_curves(curves: dict, titles: dict, path) -> Path | None:
    """``learning_curves.png``: training loss and validation mAP by epoch, one colour per row,
    one line per seed; None (nothing drawn) without validated runs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mgtr_ref.utils import save_figure

    validated = {run: c for run, c in curves.items() if any("val_mAP" in p for p in c)}
    if not validated:
        return None
    rows = list(dict.fromkeys(run.rpartition("-seed")[0] for run in validated))
    colours = dict(zip(rows, plt.get_cmap("tab10").colors, strict=False))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for run, curve in validated.items():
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
