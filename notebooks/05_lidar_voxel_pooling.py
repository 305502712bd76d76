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
# **In this notebook** $\mathcal V$ comes from our own small, pretrained and frozen
# segmentation network (how it is built and trained is notebook 5b); here we read the 57-d
# contract, pool it, and turn it into tokens, on a scene of the sample town.
#
# **In the book.** The [glossary](../book/glossary.md) gives every symbol used here with its name in
# the code; rows 15 and 16 of the [deviations table](../book/deviations.md) are the choices its code
# makes where the paper is silent or differs.

# %%
import inspect

import matplotlib.pyplot as plt
import numpy as np
import torch
from matplotlib.collections import PatchCollection
from matplotlib.patches import Rectangle

from mgtr_ref.course import TOWN, setup

rng = setup()

# %%
from mgtr_ref.io import read_scenarios
from mgtr_ref.scenario import LidarClass

scene = read_scenarios(TOWN)[0]
sweep = scene.lidar
print("scene", scene.scenario_id, " points (N, 4):", sweep.points.shape)
print("classes present:", [LidarClass(c).name for c in np.unique(sweep.labels)])

# %% [markdown]
# ## The 57-d voxel feature
# Base voxels are 0.4 m x 0.4 m in length and width (our choice: pooling by 2 and by 4 then
# gives the paper's 0.8 m and 1.6 m) and 0.75 m high, in the sensor frame. `extract` runs the
# frozen network on a sweep and returns $\mathcal V$ for every non-empty voxel, in three named
# slices:

# %%
from mgtr_ref.lidar_net.extractor import CENTRE_SLICE, CLASS_SLICE, FEATURE_SLICE, extract

out = extract(sweep.points)
print("non-empty base voxels:", len(out.keys), " feature width:", out.features.shape[1])
for name, part in (("f_v: the network's features (C_l = 32)", FEATURE_SLICE),
                   ("one-hot of the predicted class (22)", CLASS_SLICE),
                   ("voxel centre x, y, z (3)", CENTRE_SLICE)):
    print(f"  slots {part.start:2d}-{part.stop - 1:2d}  {name}")
one_hot = out.features[:, CLASS_SLICE]
print("one-hot rows sum to 1:", bool(np.allclose(one_hot.sum(1), 1.0)),
      " and equal the predicted class:",
      bool(np.array_equal(one_hot.argmax(1) + 1, out.classes)))

# %% [markdown]
# ## Pooling: the average of the non-empty children
# `pool` merges the base voxels of each $f \times f$ cell of length and width (the height bins
# stay, as the paper speaks of "length and width") and averages their features; empty voxels
# do not count.

# %%
from mgtr_ref.inputs.lidar_voxels import lidar_voxels, pool

print(inspect.getsource(pool))

# %% [markdown]
# **Check by hand.** Three base voxels of one 0.8 m cell, in the same height bin: two road
# voxels and one car voxel, with a feature of 1, 3 and 5. The pooled voxel has the feature 3,
# class fractions 2/3 road and 1/3 car, and its centre is the mean of the three centres.

# %%
keys = np.array([[0, 0, 3], [1, 0, 3], [0, 1, 3]])
feats = np.zeros((3, 57), np.float32)
feats[:, 0] = [1.0, 3.0, 5.0]
feats[[0, 1], CLASS_SLICE.start + LidarClass.ROAD - 1] = 1.0
feats[2, CLASS_SLICE.start + LidarClass.CAR - 1] = 1.0
feats[:, CENTRE_SLICE] = (keys + 0.5) * 0.4
pooled_keys, pooled = pool(keys, feats, 2)
print("pooled voxels:", len(pooled_keys), " feature 0:", float(pooled[0, 0]))
print("ROAD and CAR fractions:", round(float(pooled[0, CLASS_SLICE.start + LidarClass.ROAD - 1]), 3),
      round(float(pooled[0, CLASS_SLICE.start + LidarClass.CAR - 1]), 3))
print("centre:", [round(float(v), 3) for v in pooled[0, CENTRE_SLICE]])

# %% [markdown]
# ## Two granularities
# `lidar_voxels` pools the sweep by each factor of `lidar_pool_factors` and moves the pooled
# centres to the world frame (the token positions that the context search measures).

# %%
from mgtr_ref.inputs.config import paper

cfg = paper()
voxels = lidar_voxels(sweep, cfg)
for g, f in enumerate(cfg.lidar_pool_factors):
    print(f"granularity {g}: {f * cfg.voxel_size:.1f} m voxels -> "
          f"{int((voxels.granularity == g).sum())} pooled voxels")

# %% [markdown]
# The picture draws each pooled voxel as a square of its true size (0.8 m and 1.6 m), coloured
# by its majority predicted class, seen from above, around the self-driving car.

# %%
from mgtr_ref.viz import LIDAR_COLORS

colors = np.array([LIDAR_COLORS[LidarClass(c)] for c in range(23)])
world = sweep.points_world()
centre = sweep.sensor_to_world[:2, 3]                               # the sensor, world frame
fig, axes = plt.subplots(1, 3, figsize=(15, 5.2), sharex=True, sharey=True)
axes[0].scatter(world[:, 0], world[:, 1], s=1.5, c=colors[sweep.labels], lw=0)
axes[0].set_title(f"{len(world)} points, true classes")
for g, ax in enumerate(axes[1:]):
    sel = voxels.granularity == g
    size = cfg.voxel_size * cfg.lidar_pool_factors[g]
    cls = voxels.features[sel, CLASS_SLICE].argmax(1) + 1
    order = np.argsort(voxels.positions[sel, 2])                      # higher voxels on top
    squares = [Rectangle((x - size / 2, y - size / 2), size, size)
               for x, y in voxels.positions[sel][order, :2]]
    ax.add_collection(PatchCollection(squares, facecolor=colors[cls[order]], lw=0))
    ax.set_title(f"{int(sel.sum())} pooled voxels of {size:.1f} m (predicted class)")
present = [c for c in np.unique(sweep.labels) if c]
handles = [plt.Line2D([], [], ls="", marker="s", color=colors[c], label=LidarClass(c).name.lower())
           for c in present]
fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 12), fontsize=8)
for ax in axes:
    ax.set_aspect("equal")
    ax.set_facecolor("0.85")                                          # white lane markers show
    ax.set_xlim(centre[0] - 40, centre[0] + 40)
    ax.set_ylim(centre[1] - 40, centre[1] + 40)
    ax.set_xlabel("x (m, world)")
axes[0].set_ylabel("y (m, world)")
plt.tight_layout(rect=(0, 0.1, 1, 1))
plt.show()

# %% [markdown]
# ## Into tokens, in the agent frame
# For a target agent, the selected voxels' centres go through Γ (the centre slots are replaced
# by the agent-frame centre), and the MLP of each granularity turns the 57 numbers into a
# $C$-d token. Below, the 5 voxels nearest to a target. Two of them can share a centre: a
# 1.6 m voxel whose points all lie in one 0.8 m voxel has that voxel's centre.

# %%
from mgtr_ref.inputs.agent_polylines import target_frame
from mgtr_ref.inputs.context_search import nearest_tokens
from mgtr_ref.inputs.lidar_voxels import LidarVoxels
from mgtr_ref.model.polyline_encoder import mlp

print(inspect.getsource(LidarVoxels.in_frame))
target = scene.tracks_to_predict[0].track_index
here = scene.tracks.states[target, scene.current_time_index, :2]
nearest = nearest_tokens(voxels.positions[:, :2], here, 5)    # the 5 voxels nearest to it
local = voxels.in_frame(target_frame(scene, target), nearest)
token_mlp = mlp([57, 64, 32], final_activation=False)
with torch.no_grad():
    tokens = token_mlp(torch.from_numpy(local))
print("the 5 voxels nearest to the target -> tokens of shape", tuple(tokens.shape))
print("their centres in the target's frame:\n", np.round(local[:, CENTRE_SLICE], 2))

# %% [markdown]
# ## Implement it
# Now write the pooling of Eq. (2) yourself. Each cell below holds a stub with its docstring and
# shapes: fill in its body and run the cell. `check_code` runs your function and the
# package's on the same random inputs, a few kinds of case each, and says whether they
# agree or what differs (an error, the kind of result, the shape, the values, the case
# where they differ, the gradient), never the package's values. As committed the stubs
# are empty, so the checks say so.

# %% [markdown]
# **05.i1**: average-pooling voxels to a coarser granularity (Eq. 2).

# %%
from mgtr_ref.implement import check_code


def pool(keys, features, factor):
    """keys (V, 3) int voxel indices (x, y, height bin), features (V, F) float32 ->
    (pooled keys (V', 3), features (V', F) float32): every factor x factor block of
    cells in x and y (height bins apart) averages the voxels it holds. Rows in any
    order. (numpy)"""
    ...  # your code here


check_code("05.i1", pool)

# %% [markdown]
# ## Summary
# * Voxel features: 32 network features + 22 predicted-class slots + 3 centre coordinates = 57.
# * Average pooling over the non-empty voxels of each 0.8 m or 1.6 m cell of length and width
#   makes two granularities; the class slots become class fractions.
# * Each granularity has its own token MLP; centres are expressed in the target's frame.
#
# ## Exercises
# 1. How many pooled voxels would a third granularity of 3.2 m (`pool(out.keys, out.features,
#    8)`) add for this sweep? Check: `mgtr_ref.exercises.check("05.1", answer)`.
# 2. Dense average pooling would count empty voxels as zeros. What would that do to the pooled
#    centre of a cell that holds a single pole?
# 3. The pooled class slots are fractions. Find the 1.6 m voxels whose largest fraction is
#    below 0.5: where are they in the picture, and why there?
