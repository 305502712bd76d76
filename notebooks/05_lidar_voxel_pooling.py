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
# # 5. LiDAR voxels and their pooling into multi-granular tokens
#
# **Motivation.** HD maps miss things that change where agents go: a hedge, a wall, a
# construction zone, a plaza. LiDAR sees them. Raw point clouds are far too large for a
# motion model, so MGTR uses *voxel features* from a LiDAR segmentation network and pools them
# into a few hundred tokens at two scales.
#
# **The paper (Sec. III-A.2, IV-B).** A frozen segmentation network (LidarMultiNet) gives
# $C_l = 32$ features per voxel; appending the 22-class one-hot of the predicted label and the
# 3-D voxel centre gives $C_v = 57$, $\mathcal{V} \in \mathbb{R}^{C_v \times D \times H \times W}$.
# Average pooling (applied twice: voxels 0.8 m and 1.6 m wide) gives the granularities, and an
# MLP per granularity makes tokens:
#
# $$ F_L^{(i)} = \mathrm{MLP}_i\big(\mathcal{P}^{(i)}(\Gamma(\mathcal{V}))\big) $$
#
# **In this notebook** the 32 "extractor" slots hold hand-made point statistics and the 22
# class slots the simulator's true labels: the *interim* voxel feature
# (`lidar_features="interim"`), which keeps the 57-d contract and is easy to read by hand.
# The default, `"learned"`, takes them from our pretrained, frozen segmentation network:
# notebook 5b.

# %%
import inspect

import matplotlib.pyplot as plt
import numpy as np
import torch

from mgtr_ref.utils import seed_everything

rng = seed_everything(0)

# %%
from mgtr_ref.io import read_scenarios
from mgtr_ref.scenario import LidarClass

scene = read_scenarios("../data_samples/handmade_intersection.tfrecord")[0]
sweep = scene.lidar
print("points (N, 4):", sweep.points.shape, " classes present:",
      [LidarClass(c).name for c in np.unique(sweep.labels)])

# %% [markdown]
# ## The 57-d voxel feature
# Base voxels are 0.4 m cubes in the sensor frame (our choice: pooling twice by 2 then gives
# the paper's 0.8 m and 1.6 m).

# %%
from mgtr_ref.inputs.lidar_voxels import lidar_voxels, pool, voxel_features

print(inspect.getmodule(voxel_features).__doc__.split("\n\n")[2])

# %%
from dataclasses import replace

from mgtr_ref.inputs.config import paper

cfg = replace(paper(), lidar_features="interim")
keys, base = voxel_features(sweep.points, sweep.labels, cfg)
print("non-empty base voxels (0.4 m):", len(keys), " feature width:", base.shape[1])

# %% [markdown]
# **Check by hand: pooling averages the non-empty children.** Three points in three different
# 0.4 m voxels of one 0.8 m voxel, intensities 1, 3 and 5: the pooled intensity mean is 3.

# %%
pts = np.array([[0.1, 0.1, 0.1, 1.0], [0.5, 0.1, 0.1, 3.0], [0.1, 0.5, 0.1, 5.0]], np.float32)
k3, f3 = voxel_features(pts, np.array([18, 18, 1], np.uint8), cfg)
pk, pf = pool(k3, f3, 2)
print("base intensity means:", np.sort(f3[:, 9]).tolist(), "-> pooled:", float(pf[0, 9]))
print("pooled class fractions, ROAD and CAR:", round(float(pf[0, 32 + 17]), 3),
      round(float(pf[0, 32 + 0]), 3))

# %% [markdown]
# ## Two granularities

# %%
voxels = lidar_voxels(sweep, cfg)
for g, f in enumerate(cfg.lidar_pool_factors):
    print(f"granularity {g}: {f * cfg.voxel_size:.1f} m voxels -> "
          f"{int((voxels.granularity == g).sum())} tokens")

# %%
from mgtr_ref.viz import LIDAR_COLORS

colors = np.array([LIDAR_COLORS[LidarClass(c)] for c in range(23)])
fig, axes = plt.subplots(1, 3, figsize=(15, 5), sharex=True, sharey=True)
world = sweep.points_world()
axes[0].scatter(world[:, 0], world[:, 1], s=0.5, c=colors[sweep.labels], lw=0)
axes[0].set_title(f"{len(world)} points, by class")
for g, ax in enumerate(axes[1:]):
    sel = voxels.granularity == g
    onehot = voxels.features[sel, 32:54]
    cls = np.where(onehot.max(1) > 0, onehot.argmax(1) + 1, 0)
    size = cfg.voxel_size * cfg.lidar_pool_factors[g]
    ax.scatter(*voxels.positions[sel, :2].T, s=size * 6, marker="s", c=colors[cls], lw=0)
    ax.set_title(f"{int(sel.sum())} pooled voxels of {size:.1f} m (majority class)")
for ax in axes:
    ax.set_aspect("equal")
    ax.set_xlim(-70, 30)
    ax.set_ylim(-50, 50)
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Into tokens, in the agent frame
# For a target agent, the selected voxels' centres go through Γ (slots 54-56 are replaced by the
# agent-frame centre), and the MLP of each granularity turns the 57 numbers into a $C$-d token.

# %%
from mgtr_ref.inputs.agent_polylines import target_frame
from mgtr_ref.inputs.lidar_voxels import LidarVoxels
from mgtr_ref.model.polyline_encoder import mlp

print(inspect.getsource(LidarVoxels.in_frame))
target = scene.tracks_to_predict[0].track_index
local = voxels.in_frame(target_frame(scene, target), np.arange(5))
token_mlp = mlp([57, 64, 32], final_activation=False)
with torch.no_grad():
    tokens = token_mlp(torch.from_numpy(local))
print("5 voxels -> tokens of shape", tuple(tokens.shape))
print("their centres in the target's frame:\n", np.round(local[:, 54:57], 2))

# %% [markdown]
# ## Summary
# * Voxel features: 32 extractor slots + 22 class slots + 3 centre coordinates = 57.
# * Average pooling over non-empty voxels makes 0.8 m and 1.6 m voxels: two granularities.
# * Each granularity has its own token MLP; centres are expressed in the target's frame.
#
# ## Exercises
# 1. How many tokens would a third granularity of 3.2 m add for this sweep?
# 2. Dense average pooling would count empty voxels as zeros. What would that do to the pooled
#    centre of a voxel that holds a single pole?
# 3. Which of the 32 hand-made statistics separates a flat road voxel from a hedge voxel best?
#    (Look at planarity, slot 21, and verticality, slot 23.)
