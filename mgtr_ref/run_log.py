"""A training run's logs: TensorBoard event files, ``metrics.jsonl`` read back, and its curves
(not in the paper).

``train`` writes every record of ``metrics.jsonl`` (one per epoch and per intermediate
checkpoint, ``mgtr_ref.training``) to TensorBoard as well, into ``RUN_DIR/tensorboard``, so
that ``tensorboard --logdir RUN_DIR`` shows the run as the field's tools (MTR, UniTraj) do:

* ``train/loss/<term>`` (the epoch's mean so far of each loss term), ``train/lr`` and
  ``train/samples_per_s``, at the step of the record;
* ``val/<metric>`` (the averages: minADE, minFDE, MissRate, OverlapRate, mAP, SoftmAP) and
  ``val/<metric>/<TYPE>_<horizon>`` (per type and horizon), at the step of each epoch.

``append_record`` adds one record to ``metrics.jsonl``; a resumed run drops the records
written after its checkpoint (``truncate_after``) and purges those events (TensorBoard's
``purge_step``). ``read_metrics`` reads ``metrics.jsonl`` back and ``plot_run`` draws the loss
and validation curves (``mgtr-ref plot-run``).

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from mgtr_ref.utils import atomic_file, save_figure

CURVE_METRICS = ("mAP", "SoftmAP")           # drawn on the validation panel
RECORD_KEYS = ("kind", "epoch", "step", "lr", "loss", "samples_per_s")  # of every record


class TensorBoardLog:
    """The TensorBoard event files of one run (module docstring)."""

    def __init__(self, run_dir, purge_step: int | None = None):
        from torch.utils.tensorboard import SummaryWriter  # needs the tensorboard package

        self.writer = SummaryWriter(str(Path(run_dir) / "tensorboard"), purge_step=purge_step)

    def record(self, record: dict) -> None:
        """Write one ``metrics.jsonl`` record's numbers at its step."""
        step, add = record["step"], self.writer.add_scalar
        for term, value in record["loss"].items():
            add(f"train/loss/{term}", value, step)
        add("train/lr", record["lr"], step)
        add("train/samples_per_s", record["samples_per_s"], step)
        val = record.get("val", {})
        for metric, value in val.items():
            if metric == "by_type_and_horizon":
                for name, by_key in value.items():
                    for key, v in by_key.items():
                        add(f"val/{name}/{key}", v, step)
            else:
                add(f"val/{metric}", value, step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


def append_record(run_dir: Path, record: dict) -> None:
    """One record, a JSON line, to ``run_dir/metrics.jsonl`` (NumPy numbers as plain ones;
    NaN and infinity refused)."""
    with open(Path(run_dir) / "metrics.jsonl", "a") as fh:
        fh.write(json.dumps(record, allow_nan=False, default=_json_number) + "\n")


def truncate_after(run_dir: Path, step: int) -> None:
    """Drop the records of ``metrics.jsonl`` written after ``step`` (a run killed between its
    checkpoint and its next record) and a line torn by a kill; atomically."""
    log = Path(run_dir) / "metrics.jsonl"
    if not log.exists():
        return
    kept = [line for line in log.read_text().splitlines()
            if _parsed_step(line) is not None and _parsed_step(line) <= step]
    with atomic_file(log) as fh:
        fh.write("".join(f"{line}\n" for line in kept).encode())


def _parsed_step(line: str) -> int | None:
    try:
        return int(json.loads(line)["step"])
    except (ValueError, KeyError, TypeError):
        return None


def _json_number(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")


def read_metrics(run_dir) -> list[dict]:
    """The records of ``RUN_DIR/metrics.jsonl``, in order. A last line cut short by a kill
    (no newline) is left out; any other line that is not a record is an error naming it."""
    path = Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        raise ValueError(f"{path}: no such file (is {run_dir} a run directory of "
                         f"'mgtr-ref train'?)")
    text = path.read_text()
    lines = text.split("\n")
    records = []
    for number, line in enumerate(lines, 1):
        if not line or (number == len(lines) and not text.endswith("\n")):
            continue                                  # the empty tail, or a torn last line
        try:
            record = json.loads(line)
        except ValueError as exc:
            raise ValueError(f"{path}, line {number}: not JSON ({exc})") from exc
        missing = [key for key in RECORD_KEYS if key not in record]
        if missing or not isinstance(record["loss"], dict) or "total" not in record["loss"]:
            raise ValueError(f"{path}, line {number}: not a training record (it lacks "
                             f"{', '.join(missing) or 'loss.total'})")
        records.append(record)
    if not records:
        raise ValueError(f"{path}: no records yet (the run has not finished an epoch or a "
                         f"checkpoint)")
    return records


def plot_run(records: list[dict], out, title: str = "") -> None:
    """Two panels: the mean loss terms against the step, and the validation mAP and soft mAP
    against the epoch (with a note where the run had no validation)."""
    fig, (loss_ax, val_ax) = plt.subplots(1, 2, figsize=(11, 4))
    terms = sorted({t for r in records for t in r["loss"]}, key=lambda t: (t != "total", t))
    for term in terms:
        having = [r for r in records if term in r["loss"]]
        loss_ax.plot([r["step"] for r in having], [r["loss"][term] for r in having],
                     marker="o", ms=3, lw=2.2 if term == "total" else 1.2, label=term)
    loss_ax.set(xlabel="step", ylabel="mean loss over the epoch so far", yscale="symlog",
                title="training loss by term")
    loss_ax.legend(fontsize=8)
    epochs = [r for r in records if r.get("kind") == "epoch" and "val" in r]
    if epochs:
        for metric in CURVE_METRICS:
            val_ax.plot([r["epoch"] for r in epochs], [r["val"][metric] for r in epochs],
                        marker="o", ms=3, label=metric)
        best = max(epochs, key=lambda r: r["val"]["mAP"])
        val_ax.axvline(best["epoch"], color="grey", ls=":", lw=1,
                       label=f"best.pt (epoch {best['epoch']})")
        val_ax.legend(fontsize=8)
    else:
        val_ax.text(0.5, 0.5, "no validation in this run\n(train with --val)",
                    ha="center", va="center", transform=val_ax.transAxes)
    val_ax.set(xlabel="epoch", ylabel="average over types and horizons",
               title="validation (official metrics)")
    for ax in (loss_ax, val_ax):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, out, dpi=110)
    plt.close(fig)
