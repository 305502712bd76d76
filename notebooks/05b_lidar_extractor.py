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
# # 5b. The LiDAR feature extractor: a small pretrained, frozen segmentation network
#
# **Motivation.** Notebook 5 pooled the 57-d voxel features into tokens without asking where
# they come from. A real car has no true labels for its points: MGTR reads the voxel features
# of a LiDAR segmentation network that the car runs anyway, frozen, and appends the class that
# network *predicts*. This notebook opens that network.
#
# **The paper (Sec. III-A.2, IV-B).** LidarMultiNet, pretrained on the Waymo Open Dataset and
# frozen, gives $C_l = 32$ features per voxel from an intermediate layer. With the one-hot of
# its predicted class (22) and the voxel centre (3), each voxel carries
#
# $$ V_v = [\, f_v \in \mathbb{R}^{32},\ \mathrm{onehot}(\arg\max \ell_v) \in \{0,1\}^{22},\
#    (x_v, y_v, z_v) \,] \in \mathbb{R}^{57}. $$
#
# LidarMultiNet cannot be downloaded here, so `mgtr_ref.lidar_net` trains a small network of
# its own on simulated sweeps, ships its weights, and freezes it, as the paper does.
#
# **In the book.** The [glossary](../book/glossary.md) gives every symbol used here with its name in
# the code; rows 15, 35, 36 and 37 of the [deviations table](../book/deviations.md) are the choices
# its code makes where the paper is silent or differs.

# %%
import inspect

import matplotlib.pyplot as plt
import numpy as np
import torch

from mgtr_ref.course import ROOT, TOWN, setup
from mgtr_ref.utils import doc_part

rng = setup()

# %% [markdown]
# ## From points to voxels
# The grid is 0.4 m in x and y (pooling twice gives the paper's 0.8 m and 1.6 m) and has 8
# height bins of 0.75 m, in the sensor frame. Each non-empty voxel gets 23 statistics of its
# points and of its pillar (its height profile): the network's input.

# %%
from mgtr_ref.io import read_scenarios
from mgtr_ref.lidar_net import voxelize as voxelize_module
from mgtr_ref.lidar_net.voxelize import VoxelGrid, voxelize
from mgtr_ref.scenario import LidarClass

print(doc_part(voxelize_module, "The paper's extractor", "Labels (training)"))

# %%
scenes = read_scenarios(TOWN)
scene = max(scenes, key=lambda s: len(np.unique(s.lidar.labels)))   # the most varied sweep
sweep = scene.lidar
grid = VoxelGrid()
voxels = voxelize(sweep.points, grid, sweep.labels)
print("points:", len(sweep.points), " kept in the grid:", int(voxels.kept.sum()),
      " non-empty voxels:", len(voxels), " grid:", grid.width, "x", grid.width, "x",
      grid.z_bins)

# %% [markdown]
# **Check by hand.** The first statistic is log(1 + number of points): counting the points
# that fall into the busiest voxel must give the same number.

# %%
busiest = int(np.argmax(voxels.stats[:, 0]))
count = int((voxels.point_voxel == busiest).sum())
print("voxel", voxels.keys[busiest].tolist(), "holds", count, "points; log(1 + n) =",
      round(float(np.log1p(count)), 4), "; stats[0] =", round(float(voxels.stats[busiest, 0]), 4))

# %% [markdown]
# ## The network
# Three ideas from LiDAR detection, in brief. A **pillar** is the column of voxels standing on
# one (x, y) cell of the ground grid: looking at a pillar's height profile tells a kerb from a
# wall from a tree. A **bird's-eye view** (BEV) is the sweep seen from above as an image, one
# pixel per ground cell, its channels pooled from the voxels above that cell: ordinary 2-D
# convolutions then see the layout of a street. A **U-Net** is such a convolutional network
# that shrinks the image step by step (wider context, fewer pixels) and grows it back, each
# step joined to the same-sized one on the way down, so every pixel gets both its fine detail
# and the context of tens of metres around it.
#
# Our network puts them together in a pillar + height design that runs on a laptop CPU: a
# voxel MLP, max-pooling into a 0.8 m bird's-eye view, a small U-Net over 0.8, 1.6 and 3.2 m,
# and a voxel head whose last hidden layer has the paper's 32 channels.

# %%
from mgtr_ref.lidar_net import network
from mgtr_ref.lidar_net.network import LidarSegNet

print(doc_part(network, "The paper takes", "Shapes:"))
print(inspect.getsource(LidarSegNet.forward))

# %% [markdown]
# ## The shipped weights
# `mgtr-ref lidar-pretrain` trained them on simulated sweeps and scored them on towns it never
# saw. The checkpoint stores the command, the data and the scores; it loads with
# `torch.load(..., weights_only=True)` and comes back frozen.

# %%
from mgtr_ref.lidar_net.extractor import load_extractor

net, meta = load_extractor()
print("parameters:", sum(p.numel() for p in net.parameters()),
      " trainable:", sum(p.numel() for p in net.parameters() if p.requires_grad))
import textwrap

print("\n".join(textwrap.wrap(meta["command"], 96, subsequent_indent="    ")))
print("trained on", meta["train_sweeps"], "sweeps; validated on", meta["val_sweeps"],
      "sweeps of other towns; best epoch", meta["best_epoch"])
print("validation IoU, per point | per voxel (the class V carries):")
for name in [c.name for c in LidarClass if c.name in meta["val_iou"]] + ["mIoU"]:
    print(f"{name:>18} {meta['val_iou'][name]:.3f} | {meta['val_iou_voxel'][name]:.3f}")

# %% [markdown]
# ## Predicted against true classes
# The 16 sample scenes come from towns that neither training nor validation saw. Each point
# takes the class predicted for its voxel; IoU per class is TP / (TP + FP + FN).

# %%
from mgtr_ref.lidar_net.pretrain import confusion, iou_table

scores = iou_table(confusion(net, [(s.lidar.points, s.lidar.labels) for s in scenes]))
print("sample scenes, per-point IoU:")
for name, value in scores.items():
    print(f"{name:>18} {value:.3f}")

# %%
from mgtr_ref.lidar_net.extractor import extract
from mgtr_ref.viz import lidar_palette

colors = lidar_palette()

out = extract(sweep.points)
predicted = out.classes[out.voxels.point_voxel]                  # (N,) class of each point
xyz = sweep.points[out.voxels.kept]
truth = sweep.labels[out.voxels.kept]
from matplotlib.patches import Patch


def legend(ax, labels):
    """The 8 most frequent classes of ``labels``."""
    top = np.argsort(-np.bincount(labels, minlength=23))[:8]
    ax.legend(handles=[Patch(color=colors[c], label=LidarClass(int(c)).name.lower())
                       for c in top], loc="lower left", fontsize=7)


wrong = predicted != truth
fig, axes = plt.subplots(1, 2, figsize=(12, 6), sharex=True, sharey=True)
axes[0].scatter(xyz[:, 0], xyz[:, 1], s=0.3, c=colors[truth])
axes[0].set_title(f"{scene.scenario_id}: true classes")
legend(axes[0], truth)
# Right: where the prediction is wrong. The two class maps agree on nearly every point, so
# drawn side by side they look the same; the errors alone show where the network fails.
axes[1].scatter(xyz[~wrong, 0], xyz[~wrong, 1], s=0.3, c="0.82")
axes[1].scatter(xyz[wrong, 0], xyz[wrong, 1], s=2.0, c=colors[predicted[wrong]])
axes[1].set_title(f"the {int(wrong.sum())} wrongly classed points ({wrong.mean():.1%}), "
                  "coloured by the predicted class")
legend(axes[1], predicted[wrong])
for ax in axes:
    ax.set_aspect("equal")
    ax.set_xlim(-45, 45)
    ax.set_ylim(-45, 45)
    ax.set_xlabel("x (m, self-driving car's frame)")
axes[0].set_ylabel("y (m)")
fig.tight_layout()
plt.show()
print("points whose class is right:", round(float((~wrong).mean()), 3))
pairs = np.unique(np.stack([truth[wrong], predicted[wrong]], 1), axis=0, return_counts=True)
for (t, p), n in sorted(zip(map(tuple, pairs[0]), pairs[1]), key=lambda x: -x[1])[:3]:
    print(f"  {n:5d} {LidarClass(int(t)).name.lower()} points called "
          f"{LidarClass(int(p)).name.lower()}")

# %% [markdown]
# The network and the truth agree on 96 % of the points, so the errors are drawn alone, on the
# right: they gather at the boundaries between surfaces (kerb against sidewalk, lane markings
# against road), the classes whose points lie side by side at nearly the same height, and on
# few objects.
#
# ## The 57-d voxel feature, pooled
# The one-hot sums to 1, the centre is the voxel's, and average pooling over length and width
# (the height bins stay) gives the 0.8 m and 1.6 m granularities of notebook 5.

# %%
from mgtr_ref.inputs.config import paper
from mgtr_ref.inputs.lidar_voxels import lidar_voxels, pool
from mgtr_ref.lidar_net.extractor import CLASS_SLICE

print("V:", out.features.shape, " one-hot sums:", np.unique(out.features[:, CLASS_SLICE].sum(1)))
for factor in (2, 4):
    keys, pooled = pool(out.keys, out.features, factor)
    print(f"pooled by {factor} ({0.4 * factor:.1f} m): {len(keys)} voxels")
tokens = lidar_voxels(sweep, paper())
print("LiDAR tokens per granularity:", np.bincount(tokens.granularity).tolist())

# %% [markdown]
# ## A real sweep: Argoverse 2
# No labels exist for it: the picture is the check. Its points are moved to the top LiDAR's
# position (from the log's calibration) and intensities scaled to [0, 1]. The sample
# (`../shared/data/real/av2`, Argoverse 2, CC BY-NC-SA 4.0) is not part of this project, and
# neither is this cell's output: the committed notebook leaves it empty. Run the cell where
# the sample is present to see the picture.

# %% tags=["nbval-ignore-output"]
from pathlib import Path

from mgtr_ref.lidar_net.av2 import read_av2_sweep

log = ROOT.parent / "shared" / "data" / "real" / "av2" / "sensor_7fab2350"  # beside the clone
if log.exists():
    real = read_av2_sweep(sorted((log / "sensors" / "lidar").glob("*.feather"))[0])
    real_out = extract(real)
    cls = real_out.classes[real_out.voxels.point_voxel]
    pts = real[real_out.voxels.kept]
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.scatter(pts[:, 0], pts[:, 1], s=0.3, c=colors[cls])
    ax.set_aspect("equal")
    ax.set_xlim(-45, 45)
    ax.set_ylim(-45, 45)
    ax.set_title("Argoverse 2 sweep: predicted classes")
    legend(ax, cls)
    plt.show()
    names, counts = np.unique(cls, return_counts=True)
    for c, n in sorted(zip(names, counts), key=lambda t: -t[1])[:8]:
        print(f"{LidarClass(int(c)).name:>18} {n / len(cls):.3f}")
else:
    print("Argoverse 2 sample absent: skipped")

# %% [markdown]
# **What the domain gap looks like.** The committed notebook has no picture here (the
# Argoverse sample is not ours to ship); this is what we read off it when we ran the cell with
# the sample present, and what you will see if you have it. What transfers: the road around the car, and the walls along the streets (building). What
# does not: real parked and moving cars, with curved bodies, glass that returns nothing and
# two stacked sensors, come out as pedestrians, bicycles or vegetation, and hardly ever as
# car; about 60 % of all points are called building, because in the town every tall, flat
# surface is one; and no lane markers are found, because real intensities follow surface
# reflectance on another scale, while ours are a constant per class. A network for real
# sweeps needs real labelled sweeps (the paper's LidarMultiNet is trained on Waymo's), or at
# least intensities and shapes closer to real ones in the simulator.

# %% [markdown]
# ## Summary
# * A sweep becomes voxels of 0.4 m x 0.4 m x 0.75 m with 23 statistics each.
# * A small pillar + height network, pretrained on simulated sweeps and frozen, gives every
#   voxel 32 features and a predicted class; with the centre, that is the paper's 57-d V.
# * These are the features every LiDAR token is made of (`mgtr_ref.inputs.lidar_voxels`).
# * On towns it never saw it segments well (per-point mIoU 0.709 on the validation towns, 0.814
#   on the sample towns); on a real sweep it finds the road and the walls but not the cars: a
#   simulator-to-real gap, not a bug.
#
# ## Exercises
# 1. Train a network for 5 epochs and compare its per-class IoU with the shipped one. Make
#    the sweeps and train it in a terminal, as the README's section *The LiDAR extractor*
#    does, with `--epochs 5` and another `--out` (simulating the 576 sweeps takes a few minutes
#    on 2 cores). Then load it with `load_extractor(path)`.
# 2. Which classes does the network confuse most? Print the largest off-diagonal entries of
#    `confusion(net, ...)`.
# 3. Replace the predicted one-hot with the one-hot of the true labels and think about what
#    the motion model would then learn that a real car could not provide.
