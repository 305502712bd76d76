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
# # 12. What LiDAR changes, case by case (the paper's Fig. 3 on our scenes)
#
# **Motivation.** Averages hide the cases a design is for. The paper's Fig. 3 shows two of
# them: a pedestrian walking on ground the HD map does not draw (a sidewalk, a plaza), and a
# vehicle at a construction zone whose cones and barriers only the LiDAR sees. MTR, with the
# map alone, predicts the pedestrian onto the road and the vehicle through the cones; MGTR,
# with multi-granular LiDAR tokens, does not. Here the same comparison is made on the sample
# town with the two models we ship: the Table III **baseline** (coarse map only, no LiDAR,
# MTR's fixed-offset search) and the **full** model, both trained by the `laptop` protocol
# on the same 1,200 scenes with the same seed (notebook 11). The 16 sample-town scenes come
# from towns neither model has seen.
#
# **What you will see.** The two models and where they come from (Sec. 1), how the cases are
# found without looking at any model (Sec. 2), the two cases drawn side by side over the LiDAR
# points coloured by class (Sec. 3), and the same comparison averaged over every such agent of
# the 16 scenes (Sec. 4), which is the honest version of Sec. 3.
#
# **In the book.** The [glossary](../book/glossary.md) gives every symbol used here with its name in
# the code; row 44 of the [deviations table](../book/deviations.md) is the choice its code makes
# where the paper is silent or differs.

# %%
import matplotlib.pyplot as plt
import numpy as np

from mgtr_ref.ablation.subsets import NEAR_WORKS, WALK_SHARE, restrict, subset_tracks
from mgtr_ref.demo import predictions_by_track
from mgtr_ref.io import read_scenarios
from mgtr_ref.metrics.evaluate import evaluate_predictions
from mgtr_ref.model.pretrained import provenance
from mgtr_ref.training import load_checkpoint, predict_scenarios
from mgtr_ref.course import TOWN, setup
from mgtr_ref.viz import draw_scenario

rng = setup()

# %% [markdown]
# ## 1. The two models
# `load_checkpoint("pretrained")` is the full model the README's first command runs;
# `"pretrained-baseline"` is the same protocol's first Table III row. Each carries a JSON of
# its provenance and its scores on the protocol's test towns:

# %%
models = {}
for name in ("pretrained-baseline", "pretrained"):
    about = provenance(name)
    models[about["row"]] = load_checkpoint(name)
    m = about["test_metrics"]
    print(f"{name:<20} row {about['row']:<20} protocol {about['protocol']['name']}, "
          f"test mAP {m['mAP']:.3f}, minFDE {m['minFDE']:.2f} m "
          f"(constant velocity: {about['constant_velocity_test_metrics']['mAP']:.3f}, "
          f"{about['constant_velocity_test_metrics']['minFDE']:.2f} m)")
for row, model in models.items():
    c = model.config
    print(f"{row:<20} LiDAR tokens {c.inputs.num_lidar_tokens:>3}, map polylines of "
          f"{c.inputs.map_polyline_points} points, search {c.inputs.context_search}")

# %% [markdown]
# ## 2. Finding the cases, blind to the models
# `subset_tracks` reads only a scene's LiDAR labels, map and ground truth: a pedestrian to
# predict qualifies when at least half of its future lies on walkable ground the sweep shows
# and no mapped crosswalk covers; a vehicle when it comes within 15 m of a construction-cone
# point. Which agents qualify is decided before any model is run, so the subsets cannot be
# chosen to flatter one.

# %%
scenes = read_scenarios(TOWN)
tracks = [subset_tracks(s) for s in scenes]
print(f"rules: walkable share >= {WALK_SHARE}, cones within {NEAR_WORKS} m")
for subset in ("pedestrian_unmapped", "vehicle_construction"):
    found = [(s.scenario_id, i) for s, t in zip(scenes, tracks, strict=True) for i in t[subset]]
    print(f"{subset}: {len(found)} agent(s) in {len({f[0] for f in found})} of "
          f"{len(scenes)} scenes")

# %%
predictions = {row: predict_scenarios(model, scenes) for row, model in models.items()}


def final_error(p, scene, track):
    """Endpoint error (m) at 8 s of each mode, and the modes' probabilities."""
    modes, probs = predictions_by_track(scene, p)[track]
    truth = scene.tracks.states[track, -1, :2]
    return np.linalg.norm(modes[:, -1] - truth, axis=-1), probs


# %% [markdown]
# For each subset we draw the agent where the two models' best endpoint errors differ most,
# in either direction: the most telling case, not a typical one (Sec. 4 gives the typical
# picture).

# %%
cases = {}
for subset in ("pedestrian_unmapped", "vehicle_construction"):
    best = None
    for scene, chosen in zip(scenes, tracks, strict=True):
        for track in chosen[subset]:
            if not scene.tracks.valid[track, -1]:
                continue
            gap = (final_error(predictions["baseline"], scene, track)[0].min()
                   - final_error(predictions["motion_aware_search"], scene, track)[0].min())
            if best is None or abs(gap) > abs(best[2]):
                best = (scene, track, gap)
    cases[subset] = best
    scene, track, gap = best
    print(f"{subset}: scene {scene.scenario_id}, track {track}: best 8 s error baseline "
          f"{final_error(predictions['baseline'], scene, track)[0].min():.1f} m, full "
          f"{final_error(predictions['motion_aware_search'], scene, track)[0].min():.1f} m")

# %% [markdown]
# ## 3. The two cases, baseline against the full model
# Each panel is zoomed to the agent: the map's lines, the LiDAR points coloured by class
# (sidewalk pink, other walkable ground cyan, cones orange;
# the legend beside the top right panel lists the commonest classes), the agent's history and true
# future (dashed), and the model's six modes with their probabilities (line width and label).

# %%
fig, axes = plt.subplots(2, 2, figsize=(15, 13))
titles = {"baseline": "baseline (map only)", "motion_aware_search": "full MGTR (map + LiDAR)"}
for r, (subset, (scene, track, _)) in enumerate(cases.items()):
    path = scene.tracks.states[track][scene.tracks.valid[track], :2]
    centre = path.mean(0)
    half = max(np.ptp(path, axis=0).max() / 2 + 12.0, 18.0)
    for c, row in enumerate(("baseline", "motion_aware_search")):
        shown = {track: predictions_by_track(scene, predictions[row])[track]}
        ax = draw_scenario(scene, axes[r, c], predictions=shown, legend=(r, c) == (0, 1),
                           extent=(centre[0] - half, centre[0] + half,
                                   centre[1] - half, centre[1] + half))
        err = final_error(predictions[row], scene, track)[0].min()
        ax.set_title(f"{subset}: {titles[row]}\nbest 8 s endpoint error {err:.1f} m",
                     fontsize=10)
fig.tight_layout()
plt.show()

# %% [markdown]
# Read the errors in the titles before the pictures: on the sample town's cases the two models
# differ by far less than in the paper's hand-picked figure. Both keep the pedestrian on its
# path (0.6 m each). At the construction zone neither model has a mode near the vehicle's true
# 8 s position (15.5 m and 13.9 m off): the full model's best is a little closer, and it moves
# probability between its modes, but the LiDAR does not turn a wrong prediction into a right
# one here.
#
# ## 4. Every such agent of the sample town, not one
# One picture can be found to say anything. The official metrics over *all* the subset's agents
# of the 16 scenes (few agents: treat the numbers as a direction, not an effect; notebook 11
# has the protocol's test towns with intervals):

# %%
for subset in ("pedestrian_unmapped", "vehicle_construction"):
    chosen = restrict(scenes, tracks, subset)
    agents = sum(len(s.tracks_to_predict) for s in chosen)
    for row in ("baseline", "motion_aware_search"):
        m = evaluate_predictions(chosen, predictions[row].of_scenarios(chosen))
        print(f"{subset:<22} {agents:>2} agents  {titles[row]:<26} minADE "
              f"{m.average('minADE'):5.2f}  minFDE {m.average('minFDE'):5.2f}  "
              f"MR {m.average('MissRate'):.2f}  mAP {m.average('mAP'):.3f}")

# %% [markdown]
# ## Summary
# * The cases LiDAR is for are found from the data alone (`mgtr_ref.ablation.subsets`): walkers
#   on walkable ground the map lacks, vehicles beside construction cones.
# * Side by side over the LiDAR points, the full model's modes can follow what only the sweep
#   shows; whether they do *on average* is Sec. 4 here and the subsets of notebook 11, where
#   the intervals say how sure we can be.
#
# **Exercises.**
# 1. Draw the *median* case of each subset instead of the most different one. Does the picture
#    still favour one model?
# 2. Recount the vehicle subset with `subset_tracks(scene, near_works=30.0)`: how sensitive is the subset to
#    this choice, and what does that mean for comparing subset numbers across papers?
#    Check your count: `mgtr_ref.exercises.check("12.2", answer)`.
# 3. In Sec. 3, switch the LiDAR off in the drawing (`lidar=False`): which of the full model's
#    modes would you have called wrong without seeing the points?
