"""``results.md`` and ``ablation.png`` from the results of ``mgtr_ref.ablation.results``.

The Markdown puts our rows in the paper's layout (mAP per type and averaged, mean ± std over
seeds), the other metrics, the paired differences with their 95 % intervals, the two LiDAR
subsets and the paper's Table III beside them. The picture draws average and pedestrian mAP
per row (seeds as dots, mean ± std as bars, constant velocity as a line) next to the paper's.

Deviations from the paper: none (reporting).
"""
from __future__ import annotations

from pathlib import Path

NAMES = {"mAP": "mAP", "SoftmAP": "soft mAP", "minADE": "minADE", "minFDE": "minFDE",
         "MissRate": "MR"}
TYPE_COLUMNS = ("vehicle", "pedestrian", "cyclist", "average")
SHORT = {"baseline": "baseline", "multi_granular_map": "+ multi-gran.\nmap",
         "multi_granular_lidar": "+ multi-gran.\nLiDAR",
         "motion_aware_search": "+ motion-aware\nsearch"}


def _cell(stat: dict | None, digits: int = 4) -> str:
    """mean ± std over seeds; the mean alone with one seed (its spread is unknown, not 0)."""
    if not stat or stat.get("mean") is None:
        return "–"
    if len([v for v in stat["values"] if v is not None]) < 2:
        return f"{stat['mean']:.{digits}f}"
    return f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f}"


def _number(value, digits: int = 4) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _difference(d: dict, digits: int = 4) -> str:
    if d.get("mean") is None:
        return "–"
    ci = d.get("ci95")
    interval = f" [{ci[0]:+.{digits}f}, {ci[1]:+.{digits}f}]" if ci else ""
    clear = " *" if ci and (ci[0] > 0 or ci[1] < 0) else ""
    return f"{d['mean']:+.{digits}f}{interval}{clear}"


def _row_tables(table: dict, titles: dict, rows: list, lines: list) -> None:
    seeds = len(next(iter(table["rows"].values()))["mAP/average"]["values"])
    spread = (f"mean ± std over {seeds} seeds" if seeds > 1 else
              "one seed: the seeds' spread is not measured")
    lines += [f"mAP, {spread}:", "",
              "| | " + " | ".join(c.title() for c in TYPE_COLUMNS) + " |",
              "|---" * (len(TYPE_COLUMNS) + 1) + "|"]
    base = table["baseline"]["mAP"]
    lines.append("| constant velocity | " + " | ".join(_number(base[c]) for c in TYPE_COLUMNS)
                 + " |")
    for row in rows:
        cells = [_cell(table["rows"][row][f"mAP/{c}"]) for c in TYPE_COLUMNS]
        lines.append(f"| {titles[row]} | " + " | ".join(cells) + " |")
    lines += ["", "Averages over types and horizons:", "",
              "| | " + " | ".join(NAMES.values()) + " |", "|---" * (len(NAMES) + 1) + "|"]
    lines.append("| constant velocity | " + " | ".join(
        _number(table["baseline"][m]["average"], 3) for m in NAMES) + " |")
    for row in rows:
        cells = [_cell(table["rows"][row][f"{m}/average"], 3) for m in NAMES]
        lines.append(f"| {titles[row]} | " + " | ".join(cells) + " |")
    lines += ["", "Each row minus the previous one (mean over seeds, 95 % scenario-bootstrap "
              "interval over the test scenes; positive mAP and negative errors are improvements; * "
              "where the interval excludes 0, which speaks to the test scenes' noise only, not "
              "to the seeds'):", "",
              "| | mAP | pedestrian mAP | soft mAP | minFDE | MR |", "|---|---|---|---|---|---|"]
    for row in rows[1:]:
        d = table["differences"][row]
        lines.append(f"| {titles[row]} | {_difference(d['mAP/average'])} | "
                     f"{_difference(d['mAP/pedestrian'])} | {_difference(d['SoftmAP/average'])} "
                     f"| {_difference(d['minFDE/average'], 3)} | "
                     f"{_difference(d['MissRate/average'], 3)} |")


def results_markdown(results: dict) -> str:
    """The whole ``results.md`` (module docstring)."""
    p, meta, rows, titles = results["protocol"], results["meta"], \
        results["row_order"], results["titles"]
    lines = [f"# Table III, protocol `{p['name']}`", "",
             f"- command: `{meta['command']}`",
             f"- git commit: `{meta['git_commit']}`, {meta['date']}"
             + (f" (steps run at {', '.join(f'`{c[:12]}`' for c in meta['step_commits'])})"
                if meta.get("step_commits") else ""),
             f"- machine: {meta['cpu']}, {meta['cores']} core(s)"
             + (f", GPU {meta['gpu']}" if meta.get("gpu") else "")
             + f"; torch {meta['torch']}, precision {meta['precision']}",
             f"- wall time of all steps (summed over sessions): {meta['wall_minutes']} min",
             f"- data: the first {p['train_scenes']} train and {p['test_scenes']} test scenes of "
             f"the sample town (data seed {p['data_seed']}); model preset `{p['preset']}`, "
             f"{p['epochs']} epoch(s), seeds {p['seeds']}",
             f"- scored: {results['scenes']} test scenes, {results['agents']} agents, official "
             f"metrics at the last epoch; {p['bootstrap_draws']} bootstrap draws", ""]
    _row_tables(results, titles, rows, lines)
    for name, sub in results["subsets"].items():
        lines += ["", f"## Subset `{name}`: {sub['scenes']} scenes, {sub['agents']} agents", ""]
        if sub["agents"]:
            _row_tables(sub, titles, rows, lines)
    lines += ["", "## The paper's Table III (WOMD-LiDAR val, one run per row)", "",
              "| | " + " | ".join(c.title() for c in TYPE_COLUMNS) + " |",
              "|---" * (len(TYPE_COLUMNS) + 1) + "|"]
    for row in rows:
        lines.append(f"| {titles[row]} | "
                     + " | ".join(f"{results['paper'][row][c]:.4f}" for c in TYPE_COLUMNS)
                     + " |")
    return "\n".join(lines) + "\n"


def plot_results(results: dict, path) -> Path:
    """``ablation.png``: ours (average and pedestrian mAP) beside the paper's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows, titles = results["row_order"], results["titles"]
    x = np.arange(len(rows))
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    for ax, column in zip(axes[:2], ("average", "pedestrian"), strict=True):
        stats = [results["rows"][row][f"mAP/{column}"] for row in rows]
        means = [s["mean"] if s["mean"] is not None else np.nan for s in stats]
        several = len(stats[0]["values"]) > 1
        ax.bar(x, means, yerr=[s["std"] for s in stats] if several else None,
               color="#4c72b0", alpha=0.75, capsize=5,
               label="mean ± std over seeds" if several else "one seed")
        for i, s in enumerate(stats):
            seeds = [v for v in s["values"] if v is not None]
            if several:
                ax.plot(np.full(len(seeds), i), seeds, "o", color="k", ms=4,
                        label="each seed" if i == 0 else None)
        base = results["baseline"]["mAP"][column]
        if base is not None:
            ax.axhline(base, color="#c44e52", ls="--", label="constant velocity")
        ax.set_title(f"ours: {column} mAP ({results['protocol']['name']}, "
                     f"{results['scenes']} test scenes)", fontsize=10)
        ax.set_ylabel("mAP")
        ax.set_ylim(0, 1.3 * np.nanmax([*means, base or 0]))
        ax.legend(fontsize=8, loc="upper left", ncol=2)
    for column, marker in (("average", "o-"), ("pedestrian", "s--")):
        axes[2].plot(x, [results["paper"][row][column] for row in rows], marker, label=column)
    axes[2].set_title("paper, Table III (WOMD-LiDAR val)", fontsize=10)
    axes[2].set_ylabel("mAP")
    axes[2].legend(fontsize=8)
    for ax in axes:
        ax.set_xticks(x, [SHORT.get(row, titles[row]) for row in rows], fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
