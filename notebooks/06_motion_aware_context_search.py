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
# # 6. Motion-aware context search
#
# **Motivation.** After notebooks 04 and 05 a scene has thousands of map and LiDAR tokens:
# far too many for a Transformer. Each agent must keep the few hundred that matter to *it*. A
# pedestrian needs the next 10 m around it; a fast car needs the road 80 m ahead.
#
# **The paper (Sec. III-A.3).** "For an agent of interest, we use its current velocity to
# project a future distance as the context token search prior. Through the projected position,
# we acquire $\tilde N_m$ nearest map tokens and $\tilde N_l$ nearest LiDAR tokens", with
# $\tilde N_m = 768$ and $\tilde N_l = 256$ (Sec. IV-B). MTR, the baseline of the ablation,
# instead searches around a fixed point 30 m ahead of every agent.
#
# $$ c_{\text{motion}} = p_{T_0} + \tau\, v_{T_0}, \qquad
#    c_{\text{fixed}} = p_{T_0} + R(h_{T_0}) \begin{pmatrix} 30 \\ 0 \end{pmatrix} $$
#
# The paper does not give $\tau$; we use 4 s, half the prediction horizon, so the kept tokens
# centre on the middle of the constant-velocity path and reach from now to about 8 s.
#
# **In the book.** The [glossary](../book/glossary.md) gives every symbol used here with its name in
# the code; row 17 of the [deviations table](../book/deviations.md) is the choice its code makes
# where the paper is silent or differs.

# %%
import inspect
from dataclasses import replace

import matplotlib.pyplot as plt
import numpy as np

from mgtr_ref.course import TOWN, setup

rng = setup()

# %%
from mgtr_ref.inputs.context_search import nearest_tokens, search_centre

print(inspect.getsource(search_centre))
print(inspect.getsource(nearest_tokens))

# %% [markdown]
# **Check by hand.** A car at 15 m/s heading east searches around (60, 0) m ahead of itself
# with τ = 4 s; a standing pedestrian around its own position; the fixed offset is always 30 m
# ahead, whatever the speed.

# %%
from mgtr_ref.inputs.config import InputConfig, paper

cfg, fixed = paper(), InputConfig(context_search="fixed_offset")
here = np.zeros(2)
print("car 15 m/s      :", search_centre(here, 0.0, np.array([15.0, 0.0]), cfg))
print("pedestrian still:", search_centre(here, 0.0, np.zeros(2), cfg))
print("fixed offset    :", search_centre(here, 0.0, np.array([15.0, 0.0]), fixed))

# %% [markdown]
# ## Which tokens do a slow pedestrian and a fast vehicle get?
# A sample-town scene with both: a pedestrian walking at about 1 m/s, and a vehicle at almost
# 15 m/s (54 km/h) on a through road. Its LiDAR sees what the map leaves out (sidewalks,
# walkable ground, vegetation, buildings).

# %%
from mgtr_ref.inputs.lidar_voxels import lidar_voxels
from mgtr_ref.inputs.map_polylines import map_polylines
from mgtr_ref.io import read_scenarios
from mgtr_ref.scenario import ObjectType

scene = read_scenarios(TOWN)[4]
types, states = scene.tracks.object_types, scene.tracks.states
targets = [r.track_index for r in scene.tracks_to_predict]
walker = next(t for t in targets if types[t] == ObjectType.PEDESTRIAN)
driver = max((t for t in targets if types[t] == ObjectType.VEHICLE),
             key=lambda t: np.hypot(*states[t, 10, 7:9]))          # the fastest vehicle
maps, voxels = map_polylines(scene, cfg), lidar_voxels(scene.lidar, cfg)
small = InputConfig(num_map_tokens=120, num_lidar_tokens=60)    # fewer, to see them
cases = {"pedestrian": (scene, walker), "vehicle": (scene, driver)}
for name, (s, t) in cases.items():
    state = s.tracks.states[t, 10]
    print(f"{name}: speed {np.hypot(*state[7:9]):.1f} m/s")

# %%
fig, axes = plt.subplots(2, 2, figsize=(11, 11))
for row, (name, (s, t)) in enumerate(cases.items()):
    state = s.tracks.states[t, 10]
    for col, c in enumerate((small, replace(small, context_search="fixed_offset"))):
        ax = axes[row, col]
        centre = search_centre(state[:2], float(state[6]), state[7:9], c)          # the map's
        lidar_centre = search_centre(state[:2], float(state[6]), state[7:9], c, "lidar")
        m = nearest_tokens(maps.positions[:, :2], centre, c.num_map_tokens)
        ell = nearest_tokens(voxels.positions[:, :2], lidar_centre, c.num_lidar_tokens)
        ax.plot(*maps.positions[:, :2].T, ".", color="0.85", ms=2)
        ax.plot(*maps.positions[m, :2].T, ".", color="#1e88e5", ms=4, label="kept map tokens")
        ax.plot(*voxels.positions[ell, :2].T, "s", color="#43a047", ms=3,
                label="kept LiDAR tokens")
        ax.plot(*state[:2], "o", color="#d81b60", ms=8, label=name)
        ax.arrow(*state[:2], *(state[7:9] * 1.0), width=0.4, color="#d81b60")
        ax.plot(*centre, "x", color="k", ms=10, mew=2, label="search centre")
        ax.set_title(f"{name}: {c.context_search.replace('_', ' ')}")
        ax.set_xlabel("x (m, world)")
        ax.set_ylabel("y (m, world)")
        ax.set_aspect("equal")
        ax.set_xlim(state[0] - 90, state[0] + 90)
        ax.set_ylim(state[1] - 90, state[1] + 90)
        if row == col == 0:
            ax.legend(loc="lower left", fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# The pedestrian's motion-aware tokens surround it: the lanes of the road it walks beside and
# the LiDAR tokens next to it; the fixed offset spends the map tokens 30 m ahead along its
# heading, where it will not be for half a minute. (With the fixed offset, the LiDAR tokens
# stay around the agent: MTR, whose offset this is, reads no LiDAR, and a LiDAR budget spent
# 30 m ahead kept almost nothing of a pedestrian's path; ``lidar_fixed_offset``.) For the vehicle, the motion-aware centre is 59 m ahead
# (4 s at 14.8 m/s), past the junction it is about to cross: it keeps the lanes leaving the
# junction, in each direction the car may take, and LiDAR returns beyond it, while the fixed
# offset keeps the junction itself. The straight projection also shows its weakness: the
# centre lands off the road, between the streets, and part of the LiDAR budget goes to what
# stands there (exercise 2 asks for another weakness).
#
# **Check.** The kept tokens are exactly the nearest to the centre: the farthest kept one is
# closer than the nearest dropped one.

# %%
s, t = cases["pedestrian"]
state = s.tracks.states[t, 10]
centre = search_centre(state[:2], float(state[6]), state[7:9], small)
d = np.linalg.norm(maps.positions[:, :2] - centre, axis=1)
kept = nearest_tokens(maps.positions[:, :2], centre, small.num_map_tokens)
dropped = np.setdiff1d(np.arange(len(d)), kept)
print(f"farthest kept {d[kept].max():.2f} m <= nearest dropped {d[dropped].min():.2f} m")

# %% [markdown]
# ## Implement it
# Now write the context search yourself. Each cell below holds a stub with its docstring and
# shapes: fill in its body and run the cell. `check_code` runs your function and the
# package's on the same random inputs, a few kinds of case each, and says whether they
# agree or what differs (an error, the kind of result, the shape, the values, the case
# where they differ, the gradient), never the package's values. As committed the stubs
# are empty, so the checks say so.

# %% [markdown]
# **06.i1**: the search centre, motion-aware and fixed-offset.

# %%
from mgtr_ref.implement import check_code


def search_centre(position, heading, velocity, config):
    """(2,) world xy where the agent looks for its map tokens: position + tau v with
    config.context_search == 'motion_aware' (tau = config.search_horizon), or
    config.fixed_offset (ahead, left) turned by the heading. (numpy)"""
    ...  # your code here


check_code("06.i1", search_centre)

# %% [markdown]
# **06.i2**: the nearest tokens to the centre.

# %%
def nearest_tokens(token_xy, centre, count):
    """Indices of the count tokens nearest to centre (ground-plane distance), nearest
    first: token_xy (T, 2), centre (2,) -> (min(T, count),) int64. (numpy)"""
    ...  # your code here


check_code("06.i2", nearest_tokens)

# %% [markdown]
# ## Summary
# * Each agent keeps the $\tilde N_m$ map and $\tilde N_l$ LiDAR tokens nearest to a search centre,
#   over all granularities together.
# * Motion-aware: the centre is the constant-velocity position after τ = 4 s; the baseline
#   searches the map 30 m ahead for everyone, and the LiDAR around the agent.
# * `InputConfig.context_search` switches between them (the ablation's last row).
#
# ## Exercises
# 1. Try τ = 2 s and τ = 8 s for the fast vehicle. What is lost at each end?
# 2. A car waits at a red light (speed 0) but will drive 60 m in the next 8 s. Which search
#    serves it better, and what could fix the weakness of the motion-aware one?
# 3. Count how many of the pedestrian's kept map tokens are fine (10-point) polylines.
#    Check: `mgtr_ref.exercises.check("06.3", answer)`.
