# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 11. The ablation: does each of MGTR's ideas pay, and by more than the noise?
#
# **Motivation.** Table III of the paper is its evidence that the three ideas of Sec. III-A
# matter: starting from an MTR-like baseline with one coarse map granularity, it adds the
# multi-granular map, then the multi-granular LiDAR tokens, then the motion-aware context
# search, and reports the average mAP rising 0.3474 → 0.3508 → 0.3571 → 0.3626 (pedestrians
# 0.3682 → 0.3730 → 0.3820 → 0.3935), one training run per row on the WOMD-LiDAR validation
# set. Steps of 0.003-0.006 mAP are small: is one run per row enough to tell them apart? This
# notebook reads the results of our own run of the same four rows, which trains every row with
# several seeds, scores held-out towns and puts a confidence interval on every difference.
#
# **What you will see.** What each row changes in the config (Sec. 1), the protocols and the
# one command that runs them (Sec. 2), the committed results beside the paper's (Sec. 3), how
# large the seed noise and the sampling noise of the test scenes are (Sec. 4), the two subsets
# where LiDAR should matter (Sec. 5), and the same code path run on the sample town in seconds
# (Sec. 6). Nothing here retrains the committed models.
#
# **In the book.** The [glossary](../glossary.md) gives every symbol used here with its name in
# the code; row 44 of the [deviations table](../deviations.md) is the choice its code makes
# where the paper is silent or differs.

# %%
import json
from dataclasses import asdict
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from mgtr_ref.ablation import PAPER_TABLE_III, PROTOCOLS, ROW_TITLES
from mgtr_ref.model.mgtr import ABLATION_ROWS

RESULTS = Path("../book/results")

# %% [markdown]
# ## 1. What each row changes
# `ablation(config, row)` is cumulative: each row keeps the previous one's changes. On the
# `small` preset the protocols train, these are the fields that move (everything else, the
# token budgets included, is the same in all four rows: the rows compare at equal cost):

# %%
quick = PROTOCOLS["quick"]
configs = {row: quick.config(row, seed=0) for row in ABLATION_ROWS}
fields = [("inputs", "map_polyline_points"), ("inputs", "num_lidar_tokens"),
          ("encoder", "use_lidar"), ("inputs", "context_search")]
print(f"{'row':<32}" + "".join(f"{name:>22}" for _, name in fields))
for row, config in configs.items():
    values = [asdict(getattr(config, part))[name] for part, name in fields]
    print(f"{ROW_TITLES[row]:<32}" + "".join(f"{str(v):>22}" for v in values))
same = {k for k, v in asdict(configs["baseline"].train).items()
        if all(asdict(c.train)[k] == v for c in configs.values())}
print("training fields shared by all rows:", sorted(same) == sorted(asdict(quick.config(
    "baseline", 0).train)))

# %% [markdown]
# The baseline's map tokens are 20-point (10 m) polylines only; "+ multi-granular map" adds the
# 10-point (5 m) ones *within the same budget* of nearest tokens (deviation 40); "+ multi-granular
# LiDAR" adds LiDAR voxel tokens at 0.8 m and 1.6 m (notebooks 05, 05b); "+ motion-aware
# context search" centres every search on where the agent will be rather than 30 m ahead of it
# (notebook 06).
#
# ## 2. The protocols and the command
# A laptop cannot train the paper's model on 20 % of WOMD-LiDAR for 30 epochs, so the
# protocols train the `small` preset briefly on the simulated sample town, and score each run
# at its last epoch on test towns that never train (deviation 44):

# %%
for name, p in PROTOCOLS.items():
    print(f"{name:<7} train {p.train_scenes:>5} scenes, test {p.test_scenes} scenes, "
          f"preset {p.preset}, {p.epochs} epochs, seeds {list(p.seeds)}, {p.precision}")

# %% [markdown]
# One command runs a protocol: it simulates the scenes (unless `--data` names them), fills one
# sample cache for all runs, trains every row for every seed in a child process, scores each
# run and the constant-velocity baseline on the test split, and writes `results.json`,
# `results.md` and `ablation.png`. It resumes after any stop: finished runs are skipped, an
# interrupted one continues from its last checkpoint (bit-exactly, notebook 09's engine).
#
# ```bash
# mgtr-ref ablation --protocol quick --out runs/table3-quick            # ~20 min, 1 seed
# mgtr-ref ablation --protocol laptop --out runs/table3 --seeds 0 1 2   # hours, resumable
# ```
#
# ## 3. The committed results beside the paper's
# The folder `book/results/<protocol>/` holds what that command wrote on our 2-core machine,
# with the exact command, git commit, CPU and wall time:

# %%
available = sorted(p.parent.name for p in RESULTS.glob("*/results.json"))
print("committed protocols:", available)
name = "laptop" if "laptop" in available else "quick"
results = json.loads((RESULTS / name / "results.json").read_text())
meta, protocol = results["meta"], results["protocol"]
print(f"protocol {protocol['name']}: {meta['command']}")
print(f"commit {meta['git_commit'][:12]}, {meta['date']}, {meta['cpu']}, {meta['cores']} cores, "
      f"{meta['precision']}, {meta['wall_minutes']} min")
print(f"scored on {results['scenes']} test scenes, {results['agents']} agents; "
      f"seeds {protocol['seeds']}")

# %%
rows = results["row_order"]


seeds = len(protocol["seeds"])


def mean_std(row, key, table=results):
    s = table["rows"][row][key]
    return s["mean"], s["std"]


def cell(row, key, table=results, digits=4):
    """mean ± std over seeds; the mean alone with one seed (its spread is not measured)."""
    m, s = mean_std(row, key, table)
    return f"{m:.{digits}f} ± {s:.{digits}f}" if seeds > 1 else f"{m:.{digits}f}"


print(f"{'average mAP':<32}{'ours':>16}{'paper':>9}   {'pedestrian mAP':>16}{'paper':>9}")
base = results["baseline"]["mAP"]
print(f"{'constant velocity':<32}{base['average']:>16.4f}{'':>9}   {base['pedestrian']:>16.4f}")
for row in rows:
    print(f"{ROW_TITLES[row]:<32}{cell(row, 'mAP/average'):>16}"
          f"{PAPER_TABLE_III[row]['average']:>9.4f}   {cell(row, 'mAP/pedestrian'):>16}"
          f"{PAPER_TABLE_III[row]['pedestrian']:>9.4f}")

# %% [markdown]
# First check: every row must beat constant velocity (six straight lines at 0.6-1.4 times the
# current speed, `mgtr_ref.baselines`) on average mAP and minFDE, or the model has learned
# nothing an ablation could measure:

# %%
for row in rows:
    better_map = mean_std(row, "mAP/average")[0] > results["baseline"]["mAP"]["average"]
    better_fde = mean_std(row, "minFDE/average")[0] < results["baseline"]["minFDE"]["average"]
    print(f"{ROW_TITLES[row]:<32} beats constant velocity on mAP: {better_map}, "
          f"on minFDE: {better_fde}")

# %% [markdown]
# The picture that the command wrote (our rows with seeds as dots, beside the paper's):

# %%
image = plt.imread(RESULTS / name / "ablation.png")
fig, ax = plt.subplots(figsize=(13, 4.2))
ax.imshow(image)
ax.axis("off")
plt.show()

# %% [markdown]
# ## 4. Effect sizes and noise
# Two kinds of noise hide in one number per row:
#
# * **seed noise**: the same row trained again from another seed (other initial weights and
#   batch order) scores differently. The standard deviation over seeds measures it; with one
#   seed (the `quick` protocol) it is unknown, not zero.
# * **test-set noise**: another set of test scenes would score differently. The *scenario
#   bootstrap* measures it: redraw the test scenes with replacement 1,000 times, pool the
#   official metrics again each time, and read the 2.5 % and 97.5 % points of the difference
#   between two rows. The draws are the *same* scenes for both rows (a paired comparison), so
#   the scenes that are hard for both cancel out.
#
# A difference is a measured effect when its interval excludes 0 *and* it is larger than the
# seeds' spread. The paper's steps (0.003-0.006 mAP) are the size to keep in mind:

# %%
print(f"{'step':<32}{'mAP change':>12}{'95 % interval':>22}   {'paper':>7}")
for previous, row in zip(rows[:-1], rows[1:], strict=True):
    d = results["differences"][row]["mAP/average"]
    low, high = d["ci95"]
    paper = PAPER_TABLE_III[row]["average"] - PAPER_TABLE_III[previous]["average"]
    verdict = "excludes 0" if low > 0 or high < 0 else "includes 0"
    print(f"{ROW_TITLES[row]:<32}{d['mean']:>+12.4f}   [{low:+.4f}, {high:+.4f}]   "
          f"{paper:>+7.4f}  {verdict}")
if seeds > 1:
    spread = max(mean_std(row, "mAP/average")[1] for row in rows)
    print(f"largest std over {seeds} seeds of a row's mAP: {spread:.4f}")
else:
    print("one seed: the seed noise is not measured by this run")

# %% [markdown]
# How wide is the test-set noise compared with the paper's steps? The width of each
# difference's interval says how small an effect this many test scenes can resolve:

# %%
widths = [np.subtract(*results["differences"][row]["mAP/average"]["ci95"][::-1])
          for row in rows[1:]]
steps = [PAPER_TABLE_III[b]["average"] - PAPER_TABLE_III[a]["average"]
         for a, b in zip(rows[:-1], rows[1:], strict=True)]
print(f"interval widths: {np.round(widths, 4).tolist()}; the paper's steps: "
      f"{np.round(steps, 4).tolist()}")
print("the test split resolves steps of the paper's size:", bool(max(widths) < min(steps)))

# %% [markdown]
# ## 5. Where LiDAR should matter
# The paper's Fig. 3 shows the cases LiDAR is for: pedestrians on walkable ground the HD map
# does not draw, vehicles beside construction zones. The test agents of those kinds are scored
# apart (`mgtr_ref.ablation.subsets`): pedestrians with at least half of their future on
# LiDAR-visible walkable ground outside every mapped crosswalk, and vehicles that pass within
# 15 m of construction cones. The "+ multi-granular LiDAR" step should help most there.

# %%
for subset, table in results["subsets"].items():
    print(f"{subset}: {table['agents']} agents in {table['scenes']} scenes")
    if not table["agents"]:
        continue
    for row in rows:
        print(f"   {ROW_TITLES[row]:<32} mAP {cell(row, 'mAP/average', table):<16} "
              f"minFDE {cell(row, 'minFDE/average', table, 3)}")
    d = table["differences"]["multi_granular_lidar"]
    print(f"   LiDAR step: mAP {d['mAP/average']['mean']:+.4f} "
          f"[{d['mAP/average']['ci95'][0]:+.4f}, {d['mAP/average']['ci95'][1]:+.4f}], minFDE "
          f"{d['minFDE/average']['mean']:+.3f} [{d['minFDE/average']['ci95'][0]:+.3f}, "
          f"{d['minFDE/average']['ci95'][1]:+.3f}]")

# %% [markdown]
# `results.md` beside `results.json` has every table: soft mAP, minADE, minFDE and miss rate
# per row, all differences with their intervals, and the subsets.
#
# ## 6. The same code path, in seconds
# The cell below runs the runner itself on the 16 sample-town scenes: two rows, one seed, the
# `tiny` preset for one epoch, the same scenes as train and test (so it checks the machinery,
# not generalisation). A second call finds both runs finished and only summarises.

# %%
import tempfile

from mgtr_ref.ablation import Protocol
from mgtr_ref.ablation.runner import run_ablation

work = Path(tempfile.mkdtemp())
(work / "data").mkdir()
town = Path("../data_samples/town/samples.tfrecord-00000-of-00001")
for split in ("train", "test"):
    (work / "data" / f"{split}.tfrecord-00000-of-00001").write_bytes(town.read_bytes())
tiny = Protocol("notebook", train_scenes=12, test_scenes=4, epochs=1, seeds=(0,),
                preset="tiny", bootstrap_draws=50)
said = []
small = run_ablation(tiny, work / "out", data=work / "data",
                     rows=("baseline", "multi_granular_map"), workers=0, say=said.append,
                     progress=False)
print("\n".join(line for line in said if line.startswith("[")))
print("files:", sorted(p.name for p in (work / "out").iterdir()))
print("training logs:", sorted(p.name for p in (work / "out" / "logs").iterdir()))
print("runs:", sorted(p.name for p in (work / "out" / "runs").iterdir()))

# %%
said = []
again = run_ablation(tiny, work / "out", data=work / "data",
                     rows=("baseline", "multi_granular_map"), workers=0, say=said.append,
                     progress=False)
print("\n".join(line for line in said if line.startswith("[")))
print("same results:", again["rows"] == small["rows"])

# %% [markdown]
# ## Summary
# * Table III is four cumulative configs of one model at equal token budgets; `mgtr-ref
#   ablation` trains each with several seeds, scores held-out towns, and reports mean ± std
#   over seeds and paired bootstrap intervals of every step.
# * What our run shows, and where it departs from the paper, is in Sec. 3-5 above and in
#   `book/results/*/results.md`: read the intervals before the means.
# * The paper reports one run per row; its steps of 0.003-0.006 mAP are below what one run can
#   separate from seed noise on a test split of our size.
#
# **Exercises.**
# 1. From `results["differences"]`, which step has the widest interval, and why might the
#    LiDAR step be noisier than the map step? (Hint: how many test agents have LiDAR-only
#    context?)
# 2. Run the `quick` protocol with `--seeds 1` into the same folder as seed 0's runs: how much
#    does each row's mAP move between the two seeds, compared with the steps between rows?
# 3. The bootstrap redraws scenes, not agents. Why is that the right unit when a scene's agents
#    share a map and a traffic situation?
