# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 8. Intention goals and the decoder
#
# **Motivation.** Regressing "the future" directly averages modes: halfway between turning
# left and going straight is nowhere. MGTR instead asks $K$ separate *intention queries*,
# each anchored at a typical destination (an intention goal), to propose one future each.
#
# **The paper (Sec. III-C).** "We generate $\mathcal K$ representative intention goals by
# adopting K-means clustering algorithm on endpoints of ground truth trajectories for different
# types of agents. Each intention goal represents an implicit motion mode, which can be modeled
# as a learnable positional embedding." Each decoder layer then runs self-attention among the
# $K$ queries (Eq. 5, content starting at zero), cross-attention to the context tokens chosen
# by $\gamma = \eta \cup \theta$ (Eqs. 6-7), and GMM heads (Eq. 8); "the endpoints of predicted
# trajectories will be used for positional embedding in the next decoder layer".
#
# **In the book.** The [glossary](../book/glossary.md) gives every symbol used here with its name in
# the code; rows 21, 22, 23, 24, 38 and 39 of the [deviations table](../book/deviations.md) are the
# choices its code makes where the paper is silent or differs.

# %%
import inspect
import tempfile

import matplotlib.pyplot as plt
import numpy as np
import torch

from mgtr_ref.course import HANDMADE, TOWN, setup

rng = setup()

# %% [markdown]
# ## K-means goals per agent type
# `mgtr-ref goals --data TRAIN_FILES --k 64 --out goals.npz` clusters the 8 s endpoints, in
# each agent's own frame, of every agent to predict. The three included scenes have only 12
# such agents, so here synthetic kinematic tracks (`mgtr_ref.metrics.synthetic`) stand in for a
# training split.

# %%
from mgtr_ref.inputs.frames import AgentFrame
from mgtr_ref.metrics.synthetic import kinematic_tracks
from mgtr_ref.model.intention_goals import compute_goals

print(inspect.getsource(compute_goals))
endpoints = {}
for kind in (1, 2, 3):                              # vehicle, pedestrian, cyclist
    tracks = kinematic_tracks(rng, np.full(1500, kind))           # (1500, 91, 7)
    ends = []
    for track in tracks:
        frame = AgentFrame(np.r_[track[10, :2], 0.0], float(track[10, 4]))
        ends.append(frame.points(np.r_[track[90, :2], 0.0])[:2])
    endpoints[kind] = np.array(ends)
goals = compute_goals(endpoints, k=64)
print("goals (types, K, 2):", goals.shape)

# %%
fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
for ax, kind, name in zip(axes, (1, 2, 3), ("vehicle", "pedestrian", "cyclist"), strict=True):
    ax.plot(*endpoints[kind].T, ".", color="0.8", ms=2, label="8 s endpoints")
    ax.plot(*goals[kind - 1].T, "o", color="#d81b60", ms=4, label="64 K-means goals")
    ax.plot(0, 0, "k>", ms=9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{name}: agent frame, heading +x")
axes[0].legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# **Check.** The goals spread as far as the endpoints of each type do: pedestrians' within
# about 40 m, vehicles' several times further.

# %%
for kind, name in ((1, "vehicle"), (2, "pedestrian"), (3, "cyclist")):
    print(f"{name:>10}: farthest endpoint {np.linalg.norm(endpoints[kind], axis=1).max():6.1f} m,"
          f" farthest goal {np.linalg.norm(goals[kind - 1], axis=1).max():6.1f} m")

# %% [markdown]
# ## A decoder layer
# Self-attention among the queries (skipped in the first layer, whose query content is all
# zeros), cross-attention to the keys γ, a fusion with the target agent's token:

# %%
from mgtr_ref.model.decoder import DecoderLayer, MGTRDecoder

print(inspect.getsource(DecoderLayer.forward))

# %% [markdown]
# ## The keys γ of each query (Eq. 7)
# γ is a *set* of encoder tokens, kept as a boolean mask over all $N$ of them, so no token can
# count twice: every agent token (the target's own among them), and, for map tokens and for
# LiDAR tokens separately, the union of θ (the tokens nearest the motion-aware search centre,
# shared by all queries) and η (the tokens nearest this query's predicted path). Each kind has
# its own budget, so adding LiDAR tokens adds context instead of pushing map tokens out.

# %%
print(inspect.getsource(MGTRDecoder.context_keys))

# %% [markdown]
# **Check on a sample-town scene** (an untrained `tiny` model; the keys depend only on token
# positions): every agent is a key once, and map and LiDAR keys stay within their budgets
# $|\theta| + |\eta|$.

# %%
from mgtr_ref.inputs.agent_polylines import VELOCITY
from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.io import read_scenarios
from mgtr_ref.model.mgtr import MGTR, tiny

town = read_scenarios(TOWN)[0]
cfg = tiny()
batch = collate(scene_samples(town, cfg.inputs), cfg.inputs)
untrained = MGTR(cfg, torch.from_numpy(goals[:, ::8].copy())).eval()
with torch.no_grad():
    enc = untrained.encoder(batch)
    velocity = batch.agent_features[:, 0, -1, VELOCITY]
    centres = [untrained.decoder.search_centre(velocity, kind) for kind in ("map", "lidar")]
    path = untrained.decoder.goals_for(batch.agent_types[:, 0])[:, :, None]   # layer 1: goals
    keys = untrained.decoder.context_keys(enc, centres, path)               # (B, K, N)
a, m, d = enc.num_agents, enc.num_map, cfg.decoder
print("keys (B, K, N):", tuple(keys.shape))
print("agents as keys == real agents:",
      bool(torch.equal(keys[..., :a], enc.mask[:, None, :a].expand_as(keys[..., :a]))))
print(f"map keys per query: at most {int(keys[..., a:a + m].sum(-1).max())}"
      f" (budget {d.num_motion_map_tokens} + {d.num_trajectory_map_tokens});"
      f" LiDAR keys: at most {int(keys[..., a + m:].sum(-1).max())}"
      f" (budget {d.num_motion_lidar_tokens} + {d.num_trajectory_lidar_tokens})")

# %% [markdown]
# ## The heads: anchored means
# Each layer's regression head predicts, for each query, 80 steps of $(\mu_x, \mu_y, \log
# \sigma_x, \log\sigma_y, \rho, v_x, v_y)$. The means are a residual on an anchor path,
# $\mu_t = a_t + \Delta\mu_t$: a head that had to produce a 40 m path from scratch learned it
# too slowly (it widened σ instead). The anchor leaves with the agent's current velocity $v$
# and ends at the query's position $q$, with $s = t/T$ and $T = 8$ s:
# $a_t = s^2 q + T s (1 - s)\, v$. Where $q = vT$ it is constant velocity; where $q = vT/2$
# it is uniform braking to rest. An earlier anchor, the straight run $\tfrac{t}{T} q$ at
# constant speed whatever the agent's speed, made every vehicle that shares a goal predict
# nearly the same path and lost to constant velocity at 3 s (deviation 38).

# %%
source = inspect.getsource(MGTRDecoder.forward)
print(source[source.index("        for layer"):])

# %% [markdown]
# ## How the queries move through the layers
# A `tiny` model (8 goals; 3 decoder layers here instead of its 2) trained briefly on the
# included scenes. Each query starts at its goal (layer 1); each later layer starts from the
# endpoint the layer before it predicted.

# %%
from dataclasses import replace

from mgtr_ref.training import read_all, train

data = [HANDMADE]
cfg = tiny()
cfg = replace(cfg, decoder=replace(cfg.decoder, num_layers=3))
with tempfile.TemporaryDirectory() as run:
    model = train(cfg, data, run, epochs=300, progress=False)
scene = read_all(data)[0]
batch = collate(scene_samples(scene, cfg.inputs), cfg.inputs)
model.eval()
with torch.no_grad():
    enc, dec = model(batch)
sample = 0
final = dec.trajectories[-1][sample, :, -1, :2]
truth = batch.agent_future[sample, 0][batch.agent_future_mask[sample, 0]]
layers = len(dec.query_positions)
fig, axes = plt.subplots(1, layers, figsize=(5 * layers, 5), sharex=True, sharey=True)
for j, ax in enumerate(axes):
    means = dec.trajectories[j][sample, :, :, :2]                     # (K, T, 2)
    probs_j = torch.softmax(dec.logits[j][sample], -1)
    for k in range(means.shape[0]):
        ax.plot(*means[k].T, color="#1e88e5", lw=0.6 + 4 * float(probs_j[k]),
                alpha=0.35 + 0.65 * float(probs_j[k] / probs_j.max()))
    ax.plot(*dec.query_positions[j][sample].T, "o", color="#fb8c00", ms=6,
            label="query positions (goals, then the layer before's endpoints)")
    ax.plot(*means[:, -1].T, "x", color="#1e88e5", ms=7, mew=1.5,
            label="its 8 s endpoints (line width: probability)")
    ax.plot(*truth[:, :2].T, "--", color="#d81b60", lw=1.5, label="true future")
    ax.plot(0, 0, "k>", ms=10)
    ax.set_aspect("equal")
    ax.set_title(f"decoder layer {j + 1} of {layers}: its 8 mean trajectories")
    ax.set_xlabel("x (m, the agent's frame)")
axes[0].set_ylabel("y (m)")
axes[0].legend(fontsize=8, loc="best")
fig.tight_layout()
plt.show()

# %% [markdown]
# Each panel is one layer's prediction: each mode's path leaves the agent with its velocity and
# bends towards its query position (orange), where its anchor ends, plus the learned residual;
# the next layer's query positions are this layer's endpoints. Layer 1's most probable path
# follows the left turn but with a kink where the turn begins; layers 2 and 3, which see the
# tokens along that path, smooth it. The queries themselves hardly move between layers: in
# this tiny split the goals are the 12 training endpoints (there are fewer endpoints than $K$
# per type, so they are kept as goals), the anchored heads start every mode on a path from the
# agent's current velocity to its goal, and training only learns the residual, here the bend of
# the left turn. Which mode is right is the classifier's job:

# %% tags=["nbval-ignore-output"]
from mgtr_ref.model.losses import assign_modes

goal_set = model.decoder.goals_for(batch.agent_types[:, 0])
assigned = int(assign_modes("nearest_goal", goal_set, dec.trajectories[-1], batch.agent_future[:, 0],
                            batch.agent_future_mask[:, 0])[sample])
probs = torch.softmax(dec.logits[-1][sample], -1)
best = int(probs.argmax())
for name, k in (("mode trained on this future (nearest goal)", assigned),
                ("most probable mode", best)):
    error = float((final[k] - truth[-1, :2]).norm())
    print(f"{name:>44}: {k}, p = {float(probs[k]):.2f}, ends {error:5.2f} m from the truth")

# %% [markdown]
# The mode that learns this future ends on it, within a few decimetres, and after 300 steps
# on 3 scenes the classifier ranks it first; with fewer steps it is less settled, and ranks
# another mode first: the regression is learned before the ranking. (When the goals of a tiny
# split still held repeated endpoints, three identical queries shared one probability and
# could not be ranked at all: goals are now distinct, `compute_goals`.) Notebook 9 trains
# longer and scores the whole fit with the metrics; telling modes apart in *new* scenes
# needs a real training split.
#
# ## Does a trained model refine its modes and use its context?
# `mgtr_ref.diagnostics` measures it on any checkpoint: how far each decoder layer moves its
# modes from the position it started from, how far the mode that learns a sample's future
# (nearest goal) ends from the truth beside its bare goal, and how far the predictions move
# when a kind of token is removed (every agent but the target, the map, the LiDAR). Here: the
# shipped model (the laptop Table III protocol's full row, seed 0) on the 16 sample-town
# scenes.

# %%
from mgtr_ref.diagnostics import layer_refinement, prediction_change
from mgtr_ref.training import load_checkpoint

shipped = load_checkpoint("pretrained")
town = read_all([TOWN])
town_batch = collate([s for sc in town for s in scene_samples(sc, shipped.config.inputs)],
                     shipped.config.inputs)
for j, layer in enumerate(layer_refinement(shipped, town_batch), 1):
    print(f"layer {j}: modes move {layer['from_query_m']:.2f} m from their query; the learning "
          f"mode ends {layer['learning_mode_error_m']:.2f} m from the truth "
          f"(its goal: {layer['goal_error_m']:.2f} m)")
moves = {}
for kind in ("agents", "map", "lidar"):   # total variation to one decimal: the LiDAR's is
    change = prediction_change(shipped, town_batch, kind)    # 0.1149 on one CPU, 0.115+ on
    moves[kind] = float(change["endpoint_m"].mean())         # another, so 0.11 or 0.12
    print(f"without {kind:6}: endpoints move {moves[kind]:.2f} m, mode probabilities "
          f"{float(change['probability_tv'].mean()):.1f} (total variation)")
assert moves["lidar"] < moves["map"]

# %% [markdown]
# The decoder moves its modes a few decimetres. The first layer brings the mode that learns a
# future a little nearer the truth than its bare goal; the next two take it further away:
# this model mostly *scores* near-fixed anchors instead of refining them. Removing every
# LiDAR token moves its endpoints by centimetres but changes its mode probabilities clearly;
# removing the map moves both several times more. A Table III step can only show that a component helps if the model uses what the
# component gives, so these numbers come before any ablation. `benchmarks/context_use.py`
# prints them for any run, by type, on the LiDAR subsets and with the official metrics.
#
# ## Summary
# * Intention goals: K-means centres of 8 s endpoints per type, in the agent frame.
# * Each query carries a learned embedding of its position: the goal, then its own predicted
#   endpoint from the layer before.
# * Keys γ: every agent token, and per kind (map, LiDAR) the tokens near the agent's
#   motion-aware search centre (θ) and near the query's predicted path (η): a set, with a
#   budget per kind.
# * The means are anchored: a path that leaves with the agent's velocity and ends at the query
#   position, plus a learned residual.
# * `mgtr_ref.diagnostics` says whether a trained model moves its modes and uses each kind of
#   token.
#
# ## Exercises
# 1. Compute the goals with `compute_goals(endpoints, k=16)` instead of 64 and plot them over
#    the endpoints as above. Which manoeuvres (turns, stops, straight on) lose their own goal
#    first?
# 2. Why does the first layer need no self-attention?
# 3. Plot the η keys of one query at layer 1 and at the last layer: how do they move?
