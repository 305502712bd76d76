"""``results.md`` and ``ablation.png`` from the results of ``mgtr_ref.ablation.results``.

The Markdown puts our rows in the paper's layout (mAP per type and averaged, mean ± std over
seeds) and the other metrics; then, for each reported column, every step of Table III paired
by seed: the per-seed differences, their mean, the seed-level 95 % interval, the t test's p,
Holm's adjusted p, the exact sign-flip p with its floor, the minimum detectable effect and the
verdict (``mgtr_ref.ablation.steps``), with the paper's steps beside average mAP; the analysis
with every run where the failed-run rule left one out; the scene-only intervals, labelled as
the test scenes' noise only, and the leave-one-seed-out means; the two LiDAR subsets; the
paper's Table III. The picture draws each step's difference on one axis: the seed-level
interval, the scene-only one, every seed, and the paper's step (not bars from zero, which
hide steps of 0.01).

Deviations from the paper: none (reporting).
"""
from __future__ import annotations

from pathlib import Path

from mgtr_ref.ablation.curves import curves_markdown
from mgtr_ref.ablation.steps import FAMILY, HIGHER_IS_BETTER, primary
from mgtr_ref.utils import save_figure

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


def _signed(value, digits: int) -> str:
    return "–" if value is None else f"{value:+.{digits}f}"


def _ci(ci, digits: int) -> str:
    return "–" if not ci else f"[{ci[0]:+.{digits}f}, {ci[1]:+.{digits}f}]"


def _p(value) -> str:
    return "–" if value is None else (f"{value:.3f}" if value >= 0.001 else f"{value:.0e}")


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


def _steps_table(table: dict, titles: dict, rows: list, key: str, every_run: bool,
                 lines: list, paper: dict | None = None) -> None:
    """One line per step of ``key`` (module docstring); ``every_run``: the analysis over every
    run instead of the primary one. Values of seeds the rule left out are struck through."""
    digits = 4 if "mAP" in key else 3
    lines += ["| step | per-seed differences | mean | seed-level 95 % | p | p (Holm) | "
              "p sign-flip (floor) | MDE | verdict |" + (" paper |" if paper else ""),
              "|---" * (9 + bool(paper)) + "|"]
    for previous, row in zip(rows[:-1], rows[1:], strict=True):
        entry = table["differences"][row][key]
        a = entry.get("seed_level") if every_run else primary(entry)
        kept = None if every_run or "after_rule" not in entry else set(
            entry["after_rule"]["seeds"])
        values = ", ".join(_signed(d["value"], digits) if kept is None or d["seed"] in kept
                           else f"~~{_signed(d['value'], digits)}~~" for d in entry["per_seed"])
        paper_cell = [f"{paper[row]['average'] - paper[previous]['average']:+.4f}"] \
            if paper else []
        if a is None:
            lines.append("| " + " | ".join([titles[row], values, *["–"] * 6,
                                            "no agents of this kind", *paper_cell]) + " |")
            continue
        cells = [titles[row], values, _signed(a["mean"], digits), _ci(a["ci95"], digits),
                 _p(a["p"]), _p(a.get("p_holm")),
                 f"{_p(a['p_sign_flip'])} ({a['sign_flip_floor']:.3g})",
                 "–" if a["mde"] is None else f"{a['mde']:.{digits}f}", a.get("verdict", "–")]
        lines.append("| " + " | ".join(cells + paper_cell) + " |")


def _differences(table: dict, titles: dict, rows: list, lines: list, paper=None) -> None:
    if len(rows) < 2:
        lines += ["", "One row only: no step to compare (run two or more rows)."]
        return
    ruled = "after_rule" in table["differences"][rows[1]]["mAP/average"]
    which = "after the failed-run rule (struck-through seeds left out)" if ruled \
        else "every run"
    lines += ["", "Each step, paired by seed (this row minus the previous one, same seed): the "
              "seed-level 95 % interval holds the seeds' training noise and the test scenes' "
              "noise; p is its t test, Holm's p is adjusted over the family of these five "
              "columns and the steps; the sign-flip p is exact but conditional on the test "
              "scenes and cannot go below its floor 2/2^n; MDE is the step this protocol finds "
              "with 80 % power (two-sided 5 %). A verdict says *improves* or *worsens* only "
              f"where Holm's p < 0.05. Analysis: {which}."]
    for key in FAMILY:
        metric, kind = key.split("/")
        better = "higher" if HIGHER_IS_BETTER[metric] else "lower"
        lines += ["", f"**{NAMES[metric]}, {kind}** ({better} is better):", ""]
        _steps_table(table, titles, rows, key, False, lines,
                     paper if key == "mAP/average" else None)
    if ruled:
        lines += ["", "**mAP, average, with every run** (the sensitivity analysis):", ""]
        _steps_table(table, titles, rows, "mAP/average", True, lines)
    lines += ["", "Scene-only intervals (the scenario bootstrap with the seeds held fixed: the "
              "test scenes' noise only, so *not* evidence that a step is real) and the mean "
              "without each seed in turn:", "",
              "| step | mAP mean, scene-only 95 % | each seed, scene-only 95 % | "
              "leave-one-seed-out means |", "|---|---|---|---|"]
    for row in rows[1:]:
        d = table["differences"][row]["mAP/average"]
        each = "; ".join(f"seed {x['seed']}: {_signed(x['value'], 4)} "
                         f"{_ci(x['scene_ci95'], 4)}" for x in d["per_seed"])
        loo = ", ".join(_signed(v, 4) for v in (d.get("seed_level") or {}).get(
            "leave_one_out", [])) or "–"
        lines.append(f"| {titles[row]} | {_signed(d['mean'], 4)} {_ci(d['scene_ci95'], 4)} | "
                     f"{each} | {loo} |")


def _rule_lines(results: dict) -> list[str]:
    rule = results.get("failed_run_rule", {})
    if not rule.get("applied"):
        return [f"- failed-run rule: not applied ({rule.get('why', 'no training summaries')})"]
    failed = rule["failed"]
    return [f"- failed-run rule, fixed before the test numbers: {rule['rule']}; "
            + ("no run failed" if not failed else "failed: " + "; ".join(
                f"{f['row']} seed {f['seed']} ({f['why']})" for f in failed))]


def short_commit(commit: str) -> str:
    """A step's ``git_commit`` as ``results.md`` lists it: 12 hex digits and its
    ``+uncommitted`` mark, or, for code outside a git checkout, its sources' digest."""
    if commit.startswith("unknown"):
        return "sources " + commit.rsplit("sha256:", 1)[-1].rstrip(")")
    head, plus, rest = commit.partition("+")
    return head[:12] + plus + rest


def results_markdown(results: dict) -> str:
    """The whole ``results.md`` (module docstring)."""
    p, meta, rows, titles = results["protocol"], results["meta"], \
        results["row_order"], results["titles"]
    lines = [f"# Table III, protocol `{p['name']}`", "",
             f"- command: `{meta['command']}`",
             f"- git commit: `{meta['git_commit']}`, {meta['date']}"
             + (f" (steps run at {', '.join(f'`{short_commit(c)}`' for c in meta['step_commits'])})"
                if meta.get("step_commits") else ""),
             f"- machine: {meta['cpu']}, {meta['cores']} core(s)"
             + (f", GPU {meta['gpu']}" if meta.get("gpu") else "")
             + f"; torch {meta['torch']}, precision {meta['precision']}",
             (f"- wall time over the runner's sessions: {meta['wall_minutes']} min (its steps "
              f"one by one: {meta['step_minutes']} min; runs side by side each count theirs)"
              if "step_minutes" in meta else
              f"- wall time of all steps (summed over sessions): {meta['wall_minutes']} min"),
             f"- data: the first {p['train_scenes']} train and {p['test_scenes']} test scenes of "
             f"the sample town"
             + (f", {p['val_scenes']} validation scenes" if p.get("val_scenes") else "")
             + f" (data seed {p['data_seed']}); model preset `{p['preset']}`, "
             f"{p['epochs']} epoch(s)"
             + (f" (the learning rate halving from epoch {p['decay_start_epoch']})"
                if p.get("decay_start_epoch") is not None else "")
             + f", seeds {p['seeds']}",
             f"- scored: {results['scenes']} test scenes, {results['agents']} agents, official "
             f"metrics at the last epoch; {p['bootstrap_draws']} bootstrap draws",
             *_rule_lines(results)]
    if meta.get("restated"):
        r = meta["restated"]
        lines.append(f"- summary restated on {r['date']} at `{r['git_commit'][:12]}` from the "
                     f"stored results (no retraining): variance parts from {r['variance_from']}")
    lines.append("")
    _row_tables(results, titles, rows, lines)
    _differences(results, titles, rows, lines, results["paper"])
    for name, sub in results["subsets"].items():
        lines += ["", f"## Subset `{name}`: {sub['scenes']} scenes, {sub['agents']} agents", ""]
        if sub["agents"]:
            _row_tables(sub, titles, rows, lines)
            _differences(sub, titles, rows, lines)
    lines += curves_markdown(results.get("learning_curves", {}), titles)
    lines += ["", "## The paper's Table III (WOMD-LiDAR val, one run per row)", "",
              "| | " + " | ".join(c.title() for c in TYPE_COLUMNS) + " |",
              "|---" * (len(TYPE_COLUMNS) + 1) + "|"]
    for row in rows:
        lines.append(f"| {titles[row]} | "
                     + " | ".join(f"{results['paper'][row][c]:.4f}" for c in TYPE_COLUMNS)
                     + " |")
    return "\n".join(lines) + "\n"


def _forest(ax, results: dict, key: str, title: str) -> None:
    """One panel: each step's per-seed differences, mean, seed-level and scene-only
    intervals and the paper's step, on one horizontal axis around 0."""
    import numpy as np

    rows, paper = results["row_order"], results["paper"]
    steps = list(zip(rows[:-1], rows[1:], strict=True))
    for i, (previous, row) in enumerate(steps):
        y = len(steps) - 1 - i
        entry = results["differences"][row][key]
        a = primary(entry)
        seeds = [d["value"] for d in entry["per_seed"]]
        ax.plot(seeds, np.full(len(seeds), y + 0.18), "o", color="0.35", ms=4,
                label="each seed" if i == 0 else None)
        if entry.get("scene_ci95"):
            ax.plot(entry["scene_ci95"], [y - 0.12] * 2, color="#8da0cb", lw=2,
                    label="scene-only 95 % (seeds fixed)" if i == 0 else None)
        if a and a.get("ci95"):
            ax.plot(a["ci95"], [y, y], color="#1b4f8a", lw=4, solid_capstyle="butt",
                    label="seed-level 95 %" if i == 0 else None)
        if a:
            ax.plot(a["mean"], y, "|", color="k", ms=16, mew=2,
                    label="mean over seeds" if i == 0 else None)
        if key.startswith("mAP/"):
            kind = key.split("/")[1]
            ax.plot(paper[row][kind] - paper[previous][kind], y - 0.3, "D", color="#c44e52",
                    ms=6, label="paper's step" if i == 0 else None)
    ax.axvline(0, color="k", lw=0.8)
    labels = [SHORT.get(r, r).replace("\n", " ") + "\n" + ((primary(
        results["differences"][r][key]) or {}).get("verdict") or "no agents of this kind")
        .replace(": ", ":\n") for _, r in steps]
    ax.set_yticks(range(len(steps)), labels[::-1], fontsize=7.5)
    ax.set_ylim(-0.7, len(steps) - 0.4)
    ax.set_xlabel(f"difference from the previous row ({key.split('/')[0]}, higher is better)",
                  fontsize=8)
    ax.set_title(title, fontsize=9.5)
    ax.grid(axis="x", alpha=0.3)


def plot_results(results: dict, path) -> Path:
    """``ablation.png``: each step of average and pedestrian mAP on one axis (module
    docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = len(results["protocol"]["seeds"])
    fig, axes = plt.subplots(1, 2, figsize=(13.5, 4.6))
    for ax, key, name in ((axes[0], "mAP/average", "average mAP"),
                          (axes[1], "mAP/pedestrian", "pedestrian mAP")):
        _forest(ax, results, key, f"{name}: each step")
    fig.suptitle(f"protocol {results['protocol']['name']}: {seeds} seed{'s' * (seeds > 1)}, "
                 f"{results['scenes']} test scenes", fontsize=11)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=5, fontsize=8,
               frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 0.97), w_pad=3)
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return Path(path)
