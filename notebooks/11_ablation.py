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
# **In the book.** The [glossary](../book/glossary.md) gives every symbol used here with its name in
# the code; row 44 of the [deviations table](../book/deviations.md) is the choice its code makes
# where the paper is silent or differs.

# %%
import json
import os
from dataclasses import asdict
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from mgtr_ref.ablation import PAPER_TABLE_III, PROTOCOLS, ROW_TITLES
from mgtr_ref.course import RESULTS, TOWN, setup
from mgtr_ref.model.mgtr import ABLATION_ROWS

rng = setup()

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
# at its last epoch on test towns that never train (deviation 44). After every epoch each run
# is also scored on validation towns, which neither train nor test: the learning curves, which
# show whether a row was still learning when the protocol stopped (they choose nothing; the
# test scores are always the last epoch's):

# %%
for name, p in PROTOCOLS.items():
    print(f"{name:<7} train {p.train_scenes:>5} scenes, validation {p.val_scenes:>3}, "
          f"test {p.test_scenes} scenes, preset {p.preset}, {p.epochs} epochs, "
          f"seeds {list(p.seeds)}, {p.precision}")

# %% [markdown]
# One command runs a protocol: it simulates the scenes (unless `--data` names them), fills one
# sample cache for all runs, trains every row for every seed in a child process, scores each
# run and the constant-velocity baseline on the test split, and writes `results.json`,
# `results.md`, `ablation.png` and `learning_curves.png`. It resumes after any stop: finished runs are skipped, an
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
# **Were the rows trained long enough?** A step compares two rows after the same epochs; if one
# row were still improving when the protocol stopped, the step would measure training speed
# too. The runner scores every run on validation towns after every epoch (they choose
# nothing). The `laptop` folder above predates that; the `quick-kinematic` folder has the
# curves of the quick protocol's four rows (seed 0, 50 validation scenes):

# %%
curves = json.loads((RESULTS / "quick-kinematic" / "results.json").read_text())
for run, curve in curves["learning_curves"].items():
    print(f"{run:<26} loss {curve[0]['loss']:6.0f} -> {curve[-1]['loss']:6.0f}   "
          "validation mAP " + " ".join(f"{p['val_mAP']:.3f}" for p in curve))
image = plt.imread(RESULTS / "quick-kinematic" / "learning_curves.png")
fig, ax = plt.subplots(figsize=(12, 4))
ax.imshow(image)
ax.axis("off")
plt.show()

# %% [markdown]
# The training loss falls every epoch; the validation mAP stops rising after about three epochs
# and then moves by about 0.01 from one epoch to the next, up or down. More epochs would not
# raise it, and which row is ahead at a given epoch after the third is noise of that size:
# `results.md` gives each run's late slope with its standard error (all four flat here).

# %% [markdown]
# ## 4. Effect sizes and noise
# Two kinds of noise hide in one number per row:
#
# * **seed noise**: the same row trained again from another seed (other initial weights and
#   batch order) scores differently. With one seed (the `quick` protocol) it is unknown, not
#   zero.
# * **test-set noise**: another set of test scenes would score differently. The *scenario
#   bootstrap* measures it: redraw the test scenes with replacement 1,000 times, pool the
#   official metrics again each time, and read the 2.5 % and 97.5 % points.
#
# A step (a row minus the previous one) is a **paired** comparison: both rows are trained from
# the same seed on the same data in the same batch order, and scored on the same scenes. So
# the evidence is the list of per-seed differences $d_s$, one per seed. Their mean $\bar d$
# varies with the seeds *and* with the test scenes:
#
# $$\mathrm{Var}(\bar d) = \frac{\sigma^2_{\text{seed}}}{n} + C,$$
#
# where $\sigma^2_{\text{seed}}$ is the variance of the $d_s$ over the $n$ seeds and $C$ the
# part of the scene noise that every seed shares (the same scenes score them all; the bootstrap
# measures it as the covariance between two seeds' differences over the same draws). The
# **seed-level interval** is $\bar d \pm t_\nu \sqrt{\mathrm{Var}(\bar d)}$
# (`mgtr_ref.ablation.inference`). The **scene-only interval** redraws the scenes with the
# seeds held fixed: it leaves $\sigma^2_{\text{seed}}$ out, so it says how sure we are about
# *these three trained models*, not about the step. Here are both, for every step:

# %%
def fmt(ci, digits=4):
    return "–" if ci is None else f"[{ci[0]:+.{digits}f}, {ci[1]:+.{digits}f}]"


print(f"{'step':<31}{'per-seed differences':<28}{'scene-only 95 %':<21}{'seed-level 95 %':<21}"
      f"{'paper':>7}")
for previous, row in zip(rows[:-1], rows[1:], strict=True):
    d = results["differences"][row]["mAP/average"]
    per_seed = ", ".join(f"{x['value']:+.4f}" for x in d["per_seed"])
    paper = PAPER_TABLE_III[row]["average"] - PAPER_TABLE_III[previous]["average"]
    print(f"{ROW_TITLES[row]:<31}{per_seed:<28}{fmt(d['scene_ci95']):<21}"
          f"{fmt(d['seed_level']['ci95']):<21}{paper:>+7.4f}")

# %% [markdown]
# The map step is the lesson. Its scene-only interval excludes 0 by a wide margin, yet two of
# its three seeds say +0.002 and one says +0.038: seed 2's *baseline* trained badly (0.192
# average mAP against 0.24 for the others), and its step inherits that. Leave each seed out in
# turn and the mean moves between +0.020 and +0.002:

# %%
for row in rows[1:]:
    d = results["differences"][row]["mAP/average"]
    loo = ", ".join(f"{v:+.4f}" for v in d["seed_level"]["leave_one_out"])
    print(f"{ROW_TITLES[row]:<31} mean {d['mean']:+.4f}; without seed 0, 1, 2: {loo}")

# %% [markdown]
# ### Does an interval exclude 0, and could it have?
# An interval excludes 0 once the effect is larger than its **half**-width (not its full
# width). But an effect of one half-width is found only half of the time: the size a protocol
# finds *with 80 % power* (two-sided 5 %) is its **minimum detectable effect**, MDE ≈ 2.8
# standard errors (more with few seeds, from the $t$ distribution). A step is resolved when its
# seed-level p-value, adjusted for the 15 tests of the family (three steps × five reported
# columns, Holm's method), is below 0.05; a step smaller than the MDE is more likely missed
# than found, so "not resolved" is not "no effect". With 3 seeds the exact sign-flip test
# cannot go below $2/2^3 = 0.25$ whatever the differences are.

# %%
print(f"{'step':<31}{'half-width':>11}{'MDE':>9}{'paper':>9}{'p':>8}{'Holm p':>8}"
      f"{'sign-flip p':>12}   verdict")
for previous, row in zip(rows[:-1], rows[1:], strict=True):
    a = results["differences"][row]["mAP/average"]["seed_level"]
    paper = PAPER_TABLE_III[row]["average"] - PAPER_TABLE_III[previous]["average"]
    half = (a["ci95"][1] - a["ci95"][0]) / 2
    print(f"{ROW_TITLES[row]:<31}{half:>11.4f}{a['mde']:>9.4f}{paper:>+9.4f}{a['p']:>8.3f}"
          f"{a['p_holm']:>8.3f}{a['p_sign_flip']:>12.3f}   {a['verdict']}")
    print(f"{'':<31}could this protocol find the paper's step? {a['mde'] <= abs(paper)}")

# %% [markdown]
# The rule this notebook used to state was two-part: "the scene-only interval excludes 0 *and*
# the difference is larger than the seeds' spread". Applied in code, it passes the LiDAR step
# (−0.004: its scene-only interval excludes 0 and its mean exceeds the std of its three seeds).
# It fails because it compares the mean with the spread of *one* seed's difference, not with
# the noise of the mean (std/√n plus the shared scene part), on a std that 3 seeds measure only
# roughly. The seed-level interval weighs both noises in one number:

# %%
for row in rows[1:]:
    d = results["differences"][row]["mAP/average"]
    low, high = d["scene_ci95"]
    scene_only = low > 0 or high < 0
    spread = float(np.std([x["value"] for x in d["per_seed"]], ddof=1))
    low, high = d["seed_level"]["ci95"]
    print(f"{ROW_TITLES[row]:<31} scene-only excludes 0: {scene_only!s:<6}"
          f"|mean| > seeds' std: {abs(d['mean']) > spread!s:<6}"
          f"seed-level excludes 0: {low > 0 or high < 0}")

# %% [markdown]
# **What the committed results say.** Every row beats constant velocity by far; none of the
# three steps is resolved on average mAP. The map step's +0.014 rests on one badly trained
# baseline seed (+0.002 without it); the paper's +0.0034 lies well inside its interval. The
# LiDAR step is negative on all three seeds (−0.004 on average) and the search step is −0.001;
# the paper's +0.0063 and +0.0055 lie *outside* their seed-level intervals, so on this model
# and this town the paper's LiDAR and search gains are not reproduced, with the noise to say
# so. That is not yet evidence against the paper: the town gives LiDAR little to explain, and
# no positive control has shown that this setup finds a LiDAR effect where one is known to
# exist. And the MDEs (0.013 and 0.011) are twice the paper's steps: this protocol would miss
# a true step of the paper's size more often than not.
#
# How many seeds and test scenes would it take? The planner answers from the variance parts
# `results.json` keeps (`mgtr-ref ablation plan --from book/results/laptop --effect 0.005`):
# the fewest seeds whose MDE reaches the effect, for several test-set sizes, at the measured
# variance and (in brackets) at a pessimistic one, since 3 seeds measure a variance only
# roughly; and the hours on this machine:

# %%
from mgtr_ref.ablation.plan import plan

for effect in (0.01, 0.005):   # the folder as a path from here, to print it short
    answer = plan(Path(os.path.relpath(RESULTS / name)), effect, scenes=(500, 2000))
    print()

# %% [markdown]
# The training noise of the seeds, not the test scenes, is what costs: past 1,000 test scenes
# more scenes barely help, and a step of the paper's size needs tens of seeds per row. The
# map step's one bad seed dominates its own variance; the failed-run rule
# (`mgtr_ref.ablation.failed_runs`, fixed before any test number is seen: unfinished runs, a
# training loss that did not fall or ended more than 5 % above its row's median) is how a
# protocol leaves such runs out without choosing by the answer. These runs were trained before
# the rule, and their training logs were not kept, so it could not be applied to them.
#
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
    for key, digits in (("mAP/average", 4), ("minFDE/average", 3)):
        d = table["differences"]["multi_granular_lidar"][key]
        a = d["seed_level"]
        print(f"   LiDAR step, {key.split('/')[0]:<6}: {d['mean']:+.{digits}f}, seed-level "
              f"{fmt(a['ci95'], digits)}, scene-only {fmt(d['scene_ci95'], digits)}, Holm p "
              f"{a['p_holm']:.3f}: {a['verdict']}")

# %% [markdown]
# One effect is resolved in these results: on the 275 pedestrians beside unmapped walkable
# ground, the LiDAR step lowers minFDE on every seed (by 0.062, 0.040 and 0.092 m), and its
# seed-level interval excludes 0 after Holm's adjustment over that subset's 15 tests. It is
# what the paper argues LiDAR is for; with 3 seeds the distribution-free sign-flip test cannot
# confirm it (its floor is 0.25), and the same step's mAP there is not resolved.
#
# `results.md` beside `results.json` has every table: soft mAP, minADE, minFDE and miss rate
# per row, every step of every reported column with its seed-level inference, the scene-only
# intervals, and the subsets.
#
# ## 6. The same code path, in seconds
# The cell below runs the runner itself on the 16 sample-town scenes: two rows, one seed, the
# `tiny` preset for one epoch, the same scenes as train, validation and test (so it checks the
# machinery, not generalisation). A second call finds both runs finished and only summarises.

# %%
import tempfile

from mgtr_ref.ablation import Protocol
from mgtr_ref.ablation.runner import run_ablation

work = Path(tempfile.mkdtemp())
(work / "data").mkdir()
town = TOWN
for split in ("train", "test", "val"):
    (work / "data" / f"{split}.tfrecord-00000-of-00001").write_bytes(town.read_bytes())
tiny = Protocol("notebook", train_scenes=12, test_scenes=4, epochs=1, seeds=(0,),
                preset="tiny", bootstrap_draws=50, val_scenes=2)
said = []
small = run_ablation(tiny, work / "out", data=work / "data",
                     rows=("baseline", "multi_granular_map"), workers=0, say=said.append,
                     progress=False)
print("\n".join(line for line in said if line.startswith("[")))
print("files:", sorted(p.name for p in (work / "out").iterdir()
                      if not p.name.startswith(".")))          # .lock: one writer at a time
print("training logs:", sorted(p.name for p in (work / "out" / "logs").iterdir()))
print("runs:", sorted(p.name for p in (work / "out" / "runs").iterdir()))
(point,) = small["learning_curves"]["baseline-seed0"]      # one epoch: one point
print("the baseline's learning curve keeps, per epoch:", sorted(point))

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
#   ablation` trains each with several seeds, scores held-out towns, and reports every step
#   as a paired comparison over seeds: the per-seed differences, a seed-level 95 % interval
#   (training noise and test-scene noise together), p-values adjusted over the family, the
#   minimum detectable effect and a verdict.
# * The scene-only interval holds the seeds fixed: it is kept, labelled, and never a verdict.
# * On the committed `laptop` results (3 seeds, 500 test scenes) no step is resolved; their
#   MDEs (0.011-0.066 average mAP) are larger than the paper's steps (0.003-0.006), which need
#   tens of seeds per row (the planner, Sec. 4).
# * The paper reports one run per row; its steps are below what one run can separate from seed
#   noise on a test split of our size.
#
# **Exercises.**
# 1. From `results["differences"]`, which step has the widest seed-level interval, and which
#    seed makes it so? Compare its `leave_one_out` means with its per-seed differences, and
#    say what a failed-run rule would have had to see in training to leave that seed out.
# 2. Run the `quick` protocol with `--seeds 1` into the same folder as seed 0's runs, then
#    `mgtr-ref ablation report --from` that folder: what is the MDE of each step with two seeds,
#    and how does `mgtr-ref ablation plan --from` it compare with the plan above?
# 3. The bootstrap redraws scenes, not agents. Why is that the right unit when a scene's agents
#    share a map and a traffic situation?
