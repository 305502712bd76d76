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
# # 4. Multi-granular map polylines
#
# **Motivation.** A pedestrian cares about the next few metres of kerb and crosswalk; a car at
# 20 m/s cares about the lane 100 m ahead. One map resolution cannot serve both well. MGTR cuts
# the same map into polylines of *several lengths* and lets the encoder see all of them.
#
# **The paper (Sec. III-A.1, IV-B).** Map elements are "sampled evenly at different sample
# rates, resulting in polylines with different granularities"
# $\{P_M^{(i)}\} \in \mathbb{R}^{N_m^{(i)} \times N_s^{(i)} \times C_m}$, each encoded by its
# own PointNet-like encoder (weights not shared):
#
# $$ F_M^{(i)} = \phi\big(\mathrm{MLP}_i(\Gamma(P_M^{(i)}))\big), \qquad N_s^{(1)} = 10
#    \text{ points (5 m)},\; N_s^{(2)} = 20 \text{ points (10 m)} $$
#
# "With a high sample rate, the same road centerline will be sampled into more polylines."
#
# **In the book.** The [glossary](../book/glossary.md) gives every symbol used here with its name in
# the code; rows 13 and 14 of the [deviations table](../book/deviations.md) are the choices its code
# makes where the paper is silent or differs.

# %%
import inspect

import matplotlib.pyplot as plt
import numpy as np

from mgtr_ref.course import HANDMADE, setup
from mgtr_ref.utils import doc_part

rng = setup()

# %% [markdown]
# ## Even resampling, then cutting
# Every feature is resampled every 0.5 m along its length (polygons are closed first), then cut
# into consecutive pieces of $N_s^{(i)}$ points for each granularity.

# %%
from mgtr_ref.inputs.map_polylines import map_polylines, resample

print(inspect.getsource(resample))
line = resample(np.array([[0.0, 0, 0], [20.0, 0, 0]]), 0.5, closed=False)
print("a 20 m straight line ->", len(line), "points, spacing", float(np.diff(line[:, 0])[0]), "m")
print("cut into 10-point pieces:", -(-len(line) // 10), " and 20-point pieces:",
      -(-len(line) // 20))

# %% [markdown]
# **Check.** 41 points make 5 pieces of at most 10 points (the last holds one point) and 3
# pieces of at most 20: the finer granularity has more, shorter polylines.

# %%
from mgtr_ref.inputs.config import paper
from mgtr_ref.io import read_scenarios
from mgtr_ref.scenario import LaneCenter

scene = read_scenarios(HANDMADE)[0]
cfg = paper()
maps = map_polylines(scene, cfg)
print("map features:", len(scene.map_features))
for g, n in enumerate(cfg.map_polyline_points):
    print(f"granularity {g}: {n:2d} points ({n * cfg.map_point_spacing:.0f} m) -> "
          f"{int((maps.granularity == g).sum())} polylines")

# %%
fig, axes = plt.subplots(1, 2, figsize=(12, 5.5), sharex=True, sharey=True)
colors = plt.cm.tab10(np.arange(10))
for g, ax in enumerate(axes):
    idx = np.flatnonzero(maps.granularity == g)
    for j, p in enumerate(idx):
        pts = maps.points[p][maps.point_mask[p]]
        ax.plot(pts[:, 0], pts[:, 1], color=colors[j % 10], lw=1.3)
    ax.plot(*maps.positions[idx, :2].T, ".", color="k", ms=2)
    n = cfg.map_polyline_points[g]
    ax.set_title(f"{len(idx)} polylines of {n} points ({n // 2} m); dots: token positions")
    ax.set_aspect("equal")
    ax.set_xlim(-45, 45)
    ax.set_ylim(-45, 45)
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Point features
# Position, direction, curvature, speed limit, type and the lane's current signal:

# %%
print(doc_part(inspect.getmodule(map_polylines), "Per point", "The token position"))

# %%
lanes = [f for f in scene.map_features if isinstance(f, LaneCenter)]
turn = max(lanes, key=lambda f: abs(np.diff(np.unwrap(np.arctan2(*np.diff(f.polyline[:, 1::-1],
                                                                         axis=0).T)))).sum())
from mgtr_ref.inputs.map_polylines import point_features

pts = resample(turn.polyline, 0.5, closed=False)
feats = point_features(pts, 2, turn.speed_limit_mph * 0.44704, 0)
radius = 1 / np.abs(feats[2:-2, 5]).mean()
print(f"turning lane {turn.id}: {len(pts)} points, mean |curvature| "
      f"{np.abs(feats[2:-2, 5]).mean():.3f} 1/m, i.e. a radius of about {radius:.1f} m")
fig, ax = plt.subplots(figsize=(5, 4))
top = float(np.abs(feats[:, 5]).max())                     # a scale that the data fills
sc = ax.scatter(pts[:, 0], pts[:, 1], c=feats[:, 5], cmap="coolwarm", s=12, vmin=-top, vmax=top)
plt.colorbar(sc, label="signed curvature (1/m; + left, − right)")
ax.set_aspect("equal")
ax.set_xlabel("x (m)")
ax.set_ylabel("y (m)")
ax.set_title("curvature along a turning lane")
plt.show()

# %% [markdown]
# ## One encoder per granularity
# `MGTREncoder.map_encoders` holds one `PolylineEncoder` per granularity; each map token is
# encoded by the encoder of its own granularity, so fine and coarse features never mix weights.

# %%
from mgtr_ref.inputs import config as input_config
from mgtr_ref.model import config as model_config
from mgtr_ref.model.encoder import MGTREncoder, _by_granularity

print(inspect.getsource(_by_granularity))
encoder = MGTREncoder(input_config.paper(), model_config.paper())
print("map encoders:", len(encoder.map_encoders), " same weights?",
      encoder.map_encoders[0].pre[0].weight is encoder.map_encoders[1].pre[0].weight)

# %% [markdown]
# ## Summary
# * Map features are resampled every 0.5 m and cut into 10-point (5 m) and 20-point (10 m)
#   polylines; the same lane yields about twice as many fine polylines as coarse ones.
# * Each point carries 31 features: position, direction, curvature, speed limit, type, signal.
# * Each granularity has its own polyline encoder.
#
# ## Exercises
# 1. Add a third granularity of 40 points to `InputConfig.map_polyline_points`. How many
#    polylines does the scene now have? Check: `mgtr_ref.exercises.check("04.1", answer)`.
# 2. Why is curvature computed from evenly resampled points rather than from the raw ones?
# 3. The token position is the mean of a polyline's points. Where does it lie for a 10 m piece
#    of a tight turn, and why might that matter for the context search of notebook 06?
