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
# # 10. The Waymo motion metrics, exactly as the official evaluator computes them
#
# **Motivation.** The paper's claims are numbers: minADE, minFDE, miss rate (MR) and mAP at
# 3, 5 and 8 s per agent type (Tables I-III), "with mAP as the major evaluation metric". An
# ablation that is verified with a metric that differs from the official one verifies nothing.
# So `mgtr_ref.metrics` re-derives the official Waymo evaluator in NumPy, and its tests check it
# against the official op on 53 golden cases (agreement: 0.0 difference).
#
# **Setting.** Ground truth is 10 Hz (91 steps, "now" is index 10); the evaluator scores
# predictions at **2 Hz**: 16 steps, prediction step $i$ is track index $ts(i) = 5(i+1) + 10$.
# The horizons 3, 5, 8 s are the measurement steps $s = 5, 9, 15$. Each agent to predict gets
# $K \le 6$ scored trajectories.
#
# | metric | per agent | pooled over |
# |---|---|---|
# | minADE | $\min_k \operatorname{mean}_{i\le s} \lVert \hat y_{k,i} - y_{ts(i)}\rVert$ (valid steps) | all agents of a type |
# | minFDE | $\min_k \lVert \hat y_{k,s} - y_{ts(s)}\rVert$ | all agents of a type |
# | MR | no trajectory inside the *miss box* at $s$ | all agents of a type |
# | OverlapRate | the most likely trajectory's box hits another object | all agents of a type |
# | mAP | AP per trajectory-type bucket, TP = best-scored match | buckets, then mean |
#
# **In the book.** The [glossary](../book/glossary.md) gives every symbol used here with its name in
# the code; rows 6, 7, 8, 9, 10 and 11 of the [deviations table](../book/deviations.md) are the
# choices its code makes where the paper is silent or differs.

# %%
import inspect

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle

from mgtr_ref.course import HANDMADE, setup

rng = setup()

# %% [markdown]
# ## 1. Scoring predictions on scenes
# The project's predictions are a `Predictions` (scenario id, track id, $(P, K, T, 2)$
# trajectories, $(P, K)$ scores). Here: noisy copies of the true futures of the three sample
# scenes, from `mgtr_ref.metrics.synthetic.noisy_predictions`. `evaluate_predictions` builds
# the evaluator's arrays and returns a result with a table in the paper's layout.

# %%
from mgtr_ref.io import read_scenarios
from mgtr_ref.metrics.evaluate import evaluate_predictions
from mgtr_ref.metrics.synthetic import noisy_predictions
from mgtr_ref.predictions import Predictions

scenes = read_scenarios(HANDMADE)
sid, tid, traj = [], [], []
for scene in scenes:
    for req in scene.tracks_to_predict:
        future = scene.tracks.states[req.track_index, 11:, :2][None]   # (1, 80, 2) at 10 Hz
        traj.append(noisy_predictions(rng, future, 6, noise=1.0)[0][0])
        sid.append(scene.scenario_id)
        tid.append(int(scene.tracks.ids[req.track_index]))
predictions = Predictions(np.array(sid), np.array(tid), np.stack(traj),
                          rng.dirichlet(np.ones(6), len(sid)).astype(np.float32))
result = evaluate_predictions(scenes, predictions)
print(result.table())

# %% [markdown]
# The last block ("avg") is what papers print: the mean over the three horizons per type, and
# the unweighted mean of the 9 type × horizon values. A type without agents reports -1 in the
# op's output and is left out of the averages, never counted as -1.

# %%
from mgtr_ref.demo import predictions_by_track
from mgtr_ref.viz import draw_prediction_panels

scene = scenes[0]
shown = predictions_by_track(scene, predictions)                 # track index -> (modes, scores)
fig, axes = plt.subplots(1, 2, figsize=(13, 6.5))
draw_prediction_panels(scene, shown, axes,
                       "noisy predictions of every target (orange, width = score)")
fig.tight_layout()
plt.show()

# %% [markdown]
# ## 2. The miss box, and how speed scales it
# A trajectory *matches* when its endpoint error, rotated into the frame of the ground
# truth's heading at $ts(s)$, is small along the lane (longitudinal) and across it (lateral):
#
# $$ |\Delta_{lon}| \le c(v)\,\tau_{lon}(s), \qquad |\Delta_{lat}| \le c(v)\,\tau_{lat}(s) $$
#
# with thresholds $(\tau_{lat}, \tau_{lon})$ = (1, 2), (1.8, 3.6), (3, 6) m at 3, 5, 8 s, and
# a scale $c(v)$ of the **current** speed: 0.5 below 1.4 m/s, 1 above 11 m/s, linear between.
# A slow agent must be predicted twice as precisely as a fast one.

# %%
from mgtr_ref.metrics import CHALLENGE
from mgtr_ref.metrics.motion_metrics import _matches, _speed_scale

print(inspect.getsource(_speed_scale))
speeds = np.float32([0.5, 1.4, 6.2, 11.0, 20.0])
print("speed (m/s):", np.round(speeds.astype(float), 2).tolist())
print("scale      :", np.round(_speed_scale(speeds, CHALLENGE), 3).tolist())

# %% [markdown]
# **Check by hand.** At 6.2 m/s, half-way between 1.4 and 11, the scale is
# $0.5 + 0.5 \cdot 4.8 / 9.6 = 0.75$, as printed.

# %%
heading = np.deg2rad(30)
fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
ax = axes[0]
for v, color in ((1.0, "#c62828"), (6.2, "#ef6c00"), (11.0, "#2e7d32")):
    c = float(_speed_scale(np.float32([v]), CHALLENGE)[0])
    lon, lat = 6.0 * c, 3.0 * c                              # 8 s thresholds
    box = Rectangle((-lon, -lat), 2 * lon, 2 * lat, fill=False, color=color, lw=2,
                    label=f"{v:.1f} m/s: {2 * lon:.1f} x {2 * lat:.1f} m",
                    transform=plt.matplotlib.transforms.Affine2D().rotate(heading) + ax.transData)
    ax.add_patch(box)
ax.arrow(0, 0, 4 * np.cos(heading), 4 * np.sin(heading), width=0.12, color="k")
ax.plot(0, 0, "k*", ms=12, label="ground truth at 8 s")
ax.set_aspect("equal")
ax.set_xlim(-8, 8)
ax.set_ylim(-7, 7)
ax.legend(loc="lower right", fontsize=8)
ax.set_title("miss box at 8 s, aligned with the ground truth's heading")
ax.set_xlabel("x from the true 8 s position (m)")
ax.set_ylabel("y from the true 8 s position (m)")
v = np.linspace(0, 15, 200).astype(np.float32)
axes[1].plot(v, _speed_scale(v, CHALLENGE))
axes[1].set_xlabel("current speed (m/s)")
axes[1].set_ylabel("scale c(v)")
axes[1].set_title("the box grows linearly from 1.4 to 11 m/s")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 3. The eight trajectory types
# mAP is computed per *trajectory type* of the ground truth and then averaged over the types
# that occur, so a rare U-turn weighs as much as the many straight drives. The classifier looks
# at the current state and the last valid future state only: displacement in the start frame,
# heading change, and speed.

# %%
from mgtr_ref.metrics import TrajectoryType, classify_trajectories
from mgtr_ref.metrics.synthetic import kinematic_tracks

from mgtr_ref.metrics.trajectory_types import _apply_rules

print(inspect.getsource(_apply_rules))
tracks = kinematic_tracks(rng, np.ones(400, int))                 # (400, 91, 7) vehicles
kinds = classify_trajectories(tracks, np.ones(tracks.shape[:2], bool))
fig, axes = plt.subplots(2, 4, figsize=(12, 6))
for kind, ax in zip(TrajectoryType, axes.ravel(), strict=True):
    picks = np.flatnonzero(kinds == kind)[:6]
    for a in picks:   # each track drawn in its start frame: now at the origin, heading +x
        d = tracks[a, 10:, :2] - tracks[a, 10, :2]
        h = tracks[a, 10, 4]
        local = d @ np.array([[np.cos(h), -np.sin(h)], [np.sin(h), np.cos(h)]])
        ax.plot(local[:, 0], local[:, 1], lw=1)
    ax.plot(0, 0, "k>", ms=8)
    ax.set_title(f"{kind.name} ({int((kinds == kind).sum())})", fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
plt.suptitle("random synthetic vehicles, by trajectory type (count in brackets)")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 4. A precision-recall curve, and how mAP is formed
# Within one bucket (type × horizon × trajectory type), every scored trajectory of every agent
# is a sample: a **true positive** if it is the agent's highest-scored match, otherwise a false
# positive (also a second match!). Samples are sorted by score over *all* agents; precision
# and recall follow; AP is the area under the right-to-left maximum of precision.
# *Soft* mAP (the 2023-24 ranking metric) simply drops the second matches instead.

# %%
from mgtr_ref.metrics import check_inputs, compute_motion_metrics
from mgtr_ref.metrics.average_precision import average_precision, precision_recall
from mgtr_ref.metrics.synthetic import random_inputs

arrays = random_inputs(rng, batch=60, agents=6, noise=1.5)
inputs = check_inputs(arrays)
metrics = compute_motion_metrics(inputs)
# One bucket by hand: 20 samples drawn from a fixed pattern of TPs and FPs.
conf = np.linspace(0.95, 0.05, 20)
is_tp = np.array([1, 1, 0, 1, 0, 0, 1, 0, 1, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0], bool)
keys, precision, recall = precision_recall(np.zeros(20, int), conf, is_tp, np.array([10]))
ap = average_precision(np.zeros(20, int), conf, is_tp, np.array([10]))[0]
envelope = np.maximum.accumulate(precision[::-1])[::-1]
print(f"7 of 10 ground truths found; AP = {ap:.4f}")
print(f"area under the envelope, by hand: "
      f"{np.sum(np.diff(np.r_[0, recall]) * envelope):.4f}")
fig, ax = plt.subplots(figsize=(5.5, 4))
ax.plot(recall, precision, "o-", ms=3, label="precision-recall points")
ax.step(np.r_[0, recall], np.r_[envelope[0], envelope], where="pre", color="k", lw=1,
        label="max-precision envelope")
ax.fill_between(np.r_[0, recall], np.r_[envelope[0], envelope], step="pre", alpha=0.15)
ax.set_xlabel("recall")
ax.set_ylabel("precision")
ax.set_title(f"one bucket: AP = shaded area = {ap:.3f}")
ax.legend(fontsize=8)
plt.show()
print("mAP on 60 random scenes (rows: vehicle, pedestrian, cyclist; columns: 3, 5, 8 s)")
print(np.round(metrics.values["mAP"].astype(float), 3))
print("soft mAP")
print(np.round(metrics.values["SoftmAP"].astype(float), 3))

# %% [markdown]
# **Check.** The envelope area computed by hand above equals `average_precision`. Soft mAP is
# never lower than mAP: it only removes false positives.
#
# ## 5. Why score calibration across agents matters
# minADE, minFDE and MR only look at the *set* of trajectories of one agent. mAP ranks
# trajectories of **different agents** against each other, so it rewards scores that mean the
# same thing everywhere: a 0.6 on an easy highway car and a 0.6 on a hesitant pedestrian should
# be equally likely to be right. Keep every agent's ranking of its own modes, change only the
# scale of its scores, and only mAP moves.

# %%
# Calibrated scores, for illustration: a score that falls with the true 8 s endpoint error, so
# that equal scores mean equal quality across all agents (a model can only approximate this).
pred = arrays["prediction_trajectory"][:, :, :, 0]                      # (B, M, K, 16, 2)
truth = arrays["ground_truth_trajectory"][:, :6, CHALLENGE.track_indices()[-1], :2]  # (B, M, 2)
error = np.linalg.norm(pred[..., -1, :] - truth[:, :, None], axis=-1)  # (B, M, K)
calibrated = np.exp(-error / 3.0)
per_agent = rng.uniform(0.05, 1.0, calibrated.shape[:2] + (1,))         # (B, M, 1)
variants = {"calibrated": calibrated,
            "same, x a random factor per agent": calibrated * per_agent,
            "same, normalised per agent": calibrated / calibrated.sum(-1, keepdims=True)}
for label, score in variants.items():
    r = compute_motion_metrics(check_inputs({**arrays, "prediction_score": score}))
    print(f"{label:<36} minADE {r.average('minADE'):.4f}  MR {r.average('MissRate'):.4f}  "
          f"mAP {r.average('mAP'):.4f}")

# %% [markdown]
# Every agent keeps the order of its own modes in all three variants, so minADE and MR are
# identical; mAP drops as soon as a score of 0.6 no longer means the same on every agent.
# Normalising per agent (as many codebases do) is itself a choice that changes mAP: an agent
# with six plausible futures gets lower scores than one with a single obvious future.

# %% [markdown]
# ## 6. Overlap rate
# The most likely trajectory, with the agent's own box, must not drive through another
# object's ground-truth box. Below: a car predicted perfectly along its true path, which
# passes a parked car 80 m ahead; at 8 s their boxes intersect (exact polygon intersection,
# touching does not count).

# %%
from mgtr_ref.metrics.box_overlap import box_corners, boxes_overlap

ts = CHALLENGE.track_indices()
path_xy = np.stack([np.arange(16) * 5.0 + 5.0, np.zeros(16)], -1)     # 10 m/s along +x
boxes = np.c_[path_xy, np.full(16, 4.5), np.full(16, 2.0), np.zeros(16)]
parked = np.tile([[80.0, 0.8, 4.5, 2.0, 0.3]], (16, 1))
hit = boxes_overlap(boxes, parked)
fig, ax = plt.subplots(figsize=(11, 3.2))
for corners, h in zip(box_corners(boxes), hit, strict=True):
    ax.fill(*corners.T, fill=False, color="#c62828" if h else "#1565c0", lw=1.2)
ax.fill(*box_corners(parked[:1])[0].T, color="0.6")
ax.set_aspect("equal")
ax.set_xlim(0, 88)
ax.set_ylim(-4, 4)
ax.set_xlabel("x (m)")
ax.set_ylabel("y (m)")
when = ", ".join(f"{(i + 1) * 0.5:.1f} s" for i in np.flatnonzero(hit))
ax.set_title("the predicted car's box every 0.5 s (blue); red where it overlaps the grey "
             f"parked car: at {when}")
plt.show()

# %% [markdown]
# ## Implement it
# Now write one step of mAP yourself. Each cell below holds a stub with its docstring and
# shapes: fill in its body and run the cell. `check_code` runs your function and the
# package's on the same random inputs, a few kinds of case each, and says whether they
# agree or what differs (an error, the kind of result, the shape, the values, the case
# where they differ, the gradient), never the package's values. As committed the stubs
# are empty, so the checks say so.

# %% [markdown]
# **10.i1**: average precision of one bucket.

# %%
from mgtr_ref.implement import check_code


def average_precision(confidence, is_tp, num_gt):
    """confidence (S,), is_tp (S,) bool, num_gt ground truths -> float: sort by confidence
    (false positives first on ties), precision and recall at each sample, and sum
    p (r - r_prev) over the points of the precision envelope (each point whose
    precision is above every later one's, and the last). (numpy)"""
    ...  # your code here


check_code("10.i1", average_precision)

# %% [markdown]
# ## Summary
# * The evaluator scores 2 Hz points; 10 Hz predictions are subsampled (`traj[:, :, 4::5]`).
# * Statistics are pooled over all agents of a type in all scenes, not averaged per scene.
# * The miss box lives in the ground truth's heading frame and halves for slow agents.
# * mAP averages AP over up to 7 trajectory-type buckets (the 8 types, right U-turns counted
#   with right turns); only the best-scored match counts.
# * mAP compares scores across agents: calibration changes it, minADE and MR do not see it.
#
# ## Exercises
# 1. Set `noise=0.3` and then `noise=4` in section 1. Which metric saturates first?
# 2. Make all six scores of every agent equal. What happens to mAP, and why (hint: ties put
#    false positives first)?
# 3. Find the current speed (in m/s) at which a 2.5 m lateral error at 8 s starts to count
#    as a hit.
#    Check: `mgtr_ref.exercises.check("10.3", answer)`.
# 4. Replace the per-agent rescaling of section 5 by a rescaling per *object type*. Does mAP
#    change? (Buckets never mix types.) Check: `mgtr_ref.exercises.check("10.4", True or False)`.
# 5. Read `mgtr_ref/metrics/average_precision.py`: why are precisions compared as integer
#    ranks in `_envelope_corners` rather than by adding an offset per bucket?
