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
# # 0. The whole model in one sitting
#
# **What MGTR is.** Given 1.1 s of a driving scene (every agent's past states, the map and one
# LiDAR sweep from the self-driving car), MGTR predicts, for each agent it is asked about, six
# possible futures over the next 8 s, each a sequence of 2-D Gaussians with a probability. Its
# three ideas are in its name and in the paper's Table III: context at **several
# granularities** (map polylines of 5 m and 10 m, LiDAR voxels of 0.8 m and 1.6 m), context
# chosen by **where the agent is heading** (motion-aware context search), and a
# **Transformer** whose encoder attends locally and whose decoder starts from intention goals.
#
# This notebook runs one scene through the whole model, printing the shape at every step, so
# that each later notebook is one box of a picture you have already seen. Nothing here is
# re-implemented: every line calls the `mgtr_ref` package.
#
# | notebook | module | paper |
# |---|---|---|
# | 01 scenes, 02 the sample town | `mgtr_ref.scenario`, `mgtr_ref.io`, `mgtr_ref.town` | Sec. IV-A |
# | 03 agent polylines | `mgtr_ref.inputs.agent_polylines`, `mgtr_ref.model.polyline_encoder` | Sec. III-A.1, Eq. 1 |
# | 04 multi-granular map | `mgtr_ref.inputs.map_polylines` | Sec. III-A.1, Eq. 1 |
# | 05, 05b LiDAR voxels and their extractor | `mgtr_ref.inputs.lidar_voxels`, `mgtr_ref.lidar_net` | Sec. III-A.2, Eq. 2 |
# | 06 motion-aware context search | `mgtr_ref.inputs.context_search` | Sec. III-A.3 |
# | 07 local-attention encoder, future states | `mgtr_ref.model.encoder`, `local_attention`, `future_state` | Sec. III-B, Eqs. 3-4 |
# | 08 intention goals, decoder | `mgtr_ref.model.intention_goals`, `decoder` | Sec. III-C, Eqs. 5-8 |
# | 09 GMM heads, losses, NMS | `mgtr_ref.model.losses`, `inference` | Sec. III-C.3, III-D |
# | 10 the Waymo metrics | `mgtr_ref.metrics` | Sec. IV-A |
# | 11 Table III, 12 qualitative results | `mgtr_ref.ablation`, `mgtr_ref.demo` | Sec. IV-E (Table III), IV-D (Fig. 3) |
#
# The book adds the [deviations](../book/deviations.md) (every choice the paper leaves open), the
# [glossary](../book/glossary.md) (the paper's symbols and the code's names) and the formats.
#
# **The whole model in one page.** [MGTR in one page](../book/one_page.md) is
# `mgtr_ref/one_page.py`: everything this course takes apart, from tokens to NMS and a
# training loop, in under 500 lines of torch that import nothing of the package. Read it
# before the course for the whole picture, or after it to see the pieces fit. It trains on
# the sample town with `python -m mgtr_ref.one_page`, and `tests/test_one_page.py` checks that,
# given the package's weights, it computes the package's predictions, loss and gradients.

# %% [markdown]
# ## Setup check
# Run this first: it says what you have and stops with a message if the shipped data or
# weights are missing. (Its output names your versions, so the tests do not compare it.)

# %% tags=["nbval-ignore-output"]
import inspect
import platform
from importlib.metadata import version

import matplotlib.pyplot as plt
import numpy as np
import torch

from mgtr_ref.model.pretrained import checkpoint_path
from mgtr_ref.course import TOWN, setup

rng = setup()
print("python", platform.python_version(), "| torch", torch.__version__, "| numpy",
      np.__version__, "| mgtr_ref", version("mgtr_ref"))
assert TOWN.exists(), f"{TOWN} is missing: run this notebook from notebooks/ of the repository"
assert checkpoint_path("pretrained").exists(), "the shipped weights are missing: reinstall"
print("sample town and shipped weights: present")

# %% [markdown]
# ## The architecture (the paper's Fig. 2), with the sizes the package uses
# The picture follows the data as the paper's Fig. 2 does, left to right. The three kinds of
# context come in side by side and stay separate until the encoder: each gets its own
# encoder, one per granularity for the map and the LiDAR. The motion-aware search chooses
# which map and LiDAR tokens a target keeps, around where it will be in τ = 4 s. The intention
# goals enter the decoder from above, as its queries' first positions. Each box gives its sizes
# under the paper's configuration (`model.mgtr.paper()`) and, after the slash, under the
# `small` preset whose shipped weights we run below. $B$ is the batch (one target agent per
# sample), $N$ the number of tokens.

# %%
from mgtr_ref.model.mgtr import paper, small

big, little = paper(), small()


def sizes(c):
    """The numbers the picture prints, read from a configuration."""
    return {"A": c.inputs.max_agents, "Th": c.inputs.history_steps,
            "grans": " and ".join(str(n) for n in c.inputs.map_polyline_points),
            "M": c.inputs.num_map_tokens, "L": c.inputs.num_lidar_tokens,
            "C": c.encoder.d_model, "k": c.encoder.num_neighbors, "Je": c.encoder.num_layers,
            "K": c.decoder.num_goals, "Jd": c.decoder.num_layers, "T": c.encoder.future_steps,
            "modes": c.decoder.num_modes}


p, s = sizes(big), sizes(little)
both = lambda key: f"{p[key]}/{s[key]}"  # noqa: E731   paper / small
COLOURS = {"agent": "#fff3e0", "map": "#e8f5e9", "lidar": "#f3e5f5", "model": "#e3f2fd",
           "goal": "#fffde7"}
boxes = {  # name: (x, y, width, height, colour, title, text)
    "agents": (0.0, 6.3, 2.7, 1.4, "agent", "agent histories",
               f"(B, A, {p['Th']}, 30)\nA = {both('A')} agents"),
    "map": (0.0, 3.9, 2.7, 1.6, "map", "map polylines",
            f"{p['grans']} points\n(5 m and 10 m)\n31 features"),
    "lidar": (0.0, 1.2, 2.7, 1.9, "lidar", "LiDAR sweep",
              "frozen extractor ->\n0.4 m voxels pooled to\n0.8 m and 1.6 m (57)"),
    "search": (3.2, 1.2, 2.1, 4.3, "model", "motion-aware\ncontext search",
               f"nearest to p + τ v:\nM = {both('M')} map\nL = {both('L')} LiDAR\ntokens"),
    "agent_enc": (5.8, 6.3, 2.5, 1.4, "agent", "agent encoder", "a polyline encoder\n(B, A, C)"),
    "map_enc": (5.8, 3.9, 2.5, 1.6, "map", "map encoders", "2 polyline encoders,\none per granularity\n(B, M, C)"),
    "lidar_enc": (5.8, 1.2, 2.5, 1.9, "lidar", "LiDAR encoders", "2 voxel MLPs,\none per granularity\n(B, L, C)"),
    "encoder": (8.8, 1.2, 2.3, 6.5, "model", "local-attention\nencoder",
                f"N = A + M + L tokens\n(B, N, C), C = {both('C')}\n\n{both('Je')} layers,"
                f"\neach token attends\nto its k = {both('k')}\nnearest\n\n+ future state\n"
                f"enhancement:\nevery agent's\nT = {p['T']} steps"),
    "goals": (11.6, 7.0, 2.6, 1.3, "goal", "intention goals",
              f"K-means, K = {both('K')}\nper agent type"),
    "decoder": (11.6, 1.2, 2.6, 5.2, "model", "decoder",
                f"K queries, {both('Jd')} layers:\nself-attention,\ncross-attention to\n"
                "all agents and\nmap, LiDAR near\nτ v and each\nquery's path;\n"
                "GMM head per layer\n(B, K, T, 7)"),
    "nms": (14.7, 3.0, 1.9, 2.0, "model", "NMS",
            f"{p['modes']} trajectories\n(B, {p['modes']}, T, 2)\n+ probabilities"),
}
fig, ax = plt.subplots(figsize=(13, 7))
for x, y, w, h, colour, title, text in boxes.values():
    ax.add_patch(plt.Rectangle((x, y), w, h, facecolor=COLOURS[colour], edgecolor="#37474f"))
    ax.text(x + w / 2, y + h - 0.15, title, ha="center", va="top", fontsize=10, weight="bold")
    ax.text(x + w / 2, y + h - 0.25 - 0.3 * (title.count("\n") + 1), text, ha="center",
            va="top", fontsize=8.5)


def arrow(a, b, ya=None, yb=None):
    """From the right side of box a to the left side of box b (at heights ya, yb)."""
    xa, y0, wa, ha = boxes[a][:4]
    xb, y1, _, hb = boxes[b][:4]
    ya = y0 + ha / 2 if ya is None else ya
    yb = y1 + hb / 2 if yb is None else yb
    ax.annotate("", (xb, yb), (xa + wa, ya), arrowprops={"arrowstyle": "->", "lw": 1.2})


arrow("agents", "agent_enc")
arrow("map", "search")
arrow("lidar", "search")
arrow("search", "map_enc", 4.7, 4.7)
arrow("search", "lidar_enc", 2.15, 2.15)
for branch in ("agent_enc", "map_enc", "lidar_enc"):
    arrow(branch, "encoder")
arrow("encoder", "decoder", 3.8, 3.8)
ax.annotate("", (12.9, 6.4), (12.9, 7.0), arrowprops={"arrowstyle": "->", "lw": 1.2})
arrow("decoder", "nms")
ax.text(4.25, 6.75, "(agents: no search)", ha="center", fontsize=8, style="italic")
ax.set_xlim(-0.1, 16.7)
ax.set_ylim(0.9, 8.5)
ax.axis("off")
ax.set_title("MGTR's data flow (the paper's Fig. 2); sizes paper / small preset")
plt.show()

# %% [markdown]
# ## One scene, end to end
# A sample-town scene with its LiDAR, read from the file (notebook 1).

# %%
from mgtr_ref.io import read_scenarios

scene = read_scenarios(TOWN)[0]
print("scene", scene.scenario_id, "| tracks (A, L, 9):", scene.tracks.states.shape,
      "| map features:", len(scene.map_features), "| LiDAR points:", len(scene.lidar.points),
      "| agents to predict:", [r.track_index for r in scene.tracks_to_predict])

# %% [markdown]
# **Samples** (notebooks 3 to 6). One sample per agent to predict, everything in *that agent's*
# frame: its neighbours' polylines, the map polylines and the LiDAR voxels that the context
# search keeps. `collate` pads the samples of a batch to the same sizes: `A` is the most agents
# any sample of the batch has (8 here), not the preset's cap (32 for `small`, the picture's
# `A`). Padded rows are masked out everywhere.

# %%
from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.training import load_checkpoint

model = load_checkpoint("pretrained")
config = model.config
batch = collate(scene_samples(scene, config.inputs), config.inputs)
for name in ("agent_features", "map_points", "map_granularity", "lidar_features",
             "lidar_granularity", "agent_future"):
    print(f"{name:>18}: {tuple(getattr(batch, name).shape)}")

# %% [markdown]
# **Tokens and the encoder** (notebook 7). Each polyline and voxel becomes one token; the
# encoder refines them with local attention and predicts every agent's future.

# %%
with torch.no_grad():
    tokens, positions, mask = model.encoder.tokens(batch)
    enc = model.encoder(batch)
print("tokens before the encoder (B, N, C):", tuple(tokens.shape))
print("after it:", tuple(enc.tokens.shape), "| future states of every agent (B, A, T, 4):",
      tuple(enc.future_states.shape))

# %% [markdown]
# **The decoder** (notebook 8). $K$ queries, one per intention goal of the target's type,
# each layer reading the encoder's tokens near the query's trajectory and predicting again.

# %%
from mgtr_ref.inputs.agent_polylines import VELOCITY

with torch.no_grad():
    velocity = batch.agent_features[:, 0, -1, VELOCITY]                 # as MGTR.forward does
    dec = model.decoder(enc, batch.agent_types[:, 0], velocity)
print("decoder layers:", len(dec.logits), "| last layer's logits (B, K):",
      tuple(dec.logits[-1].shape), "| trajectories (B, K, T, 7):",
      tuple(dec.trajectories[-1].shape))

# %% [markdown]
# **NMS and the predictions** (notebook 9): the most probable, mutually distant 6 of the $K$
# trajectories, moved back to the world frame.

# %% tags=["nbval-ignore-output"]
predictions = model.predict(batch)
print("trajectories (B, 6, T, 2):", predictions.trajectory.shape, "| scores (B, 6):",
      predictions.score.shape)
print("scores of the first agent:", np.round(predictions.score[0], 3), "| sum:",
      round(float(predictions.score[0].sum()), 3))

# %% [markdown]
# **Metrics** (notebook 10): the official Waymo metrics of these predictions against the
# scene's true futures, beside constant velocity (one scene: a demonstration, not an
# evaluation; notebook 11 evaluates on 500 held-out scenes).

# %%
from mgtr_ref.baselines import constant_velocity
from mgtr_ref.metrics.evaluate import evaluate_predictions

for name, guess in (("MGTR (shipped)", predictions),
                    ("constant velocity", constant_velocity([scene]))):
    metrics = evaluate_predictions([scene], guess)
    print(f"{name:>18}: " + "  ".join(f"{m} {metrics.average(m):.2f}"
                                      for m in ("minADE", "minFDE", "MissRate", "mAP")))

# %% [markdown]
# On this one scene the shipped model has a *worse* minADE than constant velocity (2.77 m
# against 2.35 m), about the same minFDE (7.85 against 7.95 m), the same miss rate and a far
# higher mAP. Part of that mAP is only ranked scores: constant velocity's six modes are one
# path with equal scores. One scene decides nothing: on 500 test scenes of other towns the
# shipped model beats constant velocity on minFDE and miss rate for every type at 3, 5 and
# 8 s (its provenance, `provenance("pretrained")`, keeps the figures; notebook 9b compares the
# two on held-out towns, notebook 11 on the protocols' test scenes). It is small and briefly
# trained, and it reads little of its context: removing its LiDAR moves its endpoints by
# about 8 cm (`benchmarks/context_use.py`).

# %% [markdown]
# ## `MGTR.forward`, line by line
# The whole model is two calls:

# %%
from mgtr_ref.model.mgtr import MGTR

print(inspect.getsource(MGTR.forward))

# %% [markdown]
# * `self.encoder(batch)`: tokens from the polylines and voxels (notebooks 3 to 5), the local
#   attention layers (Eq. 3) and the future state enhancement (Eq. 4); it returns the refined
#   tokens, their positions, and every agent's predicted future.
# * `velocity`: the target's current velocity in its own frame, the last history step's
#   velocity features; the decoder's motion-aware search (notebook 6) reaches further ahead
#   for a faster agent.
# * `self.decoder(enc, types, velocity)`: the queries of the target type's intention goals
#   go through the decoder layers (Eqs. 5 to 8); each layer returns logits and trajectories.
#
# ## `mgtr_loss`, line by line

# %% tags=["nbval-ignore-output"]
from mgtr_ref.model.losses import mgtr_loss

print(inspect.getsource(mgtr_loss))
with torch.no_grad():
    parts = model.loss(batch)
print({name: round(float(value), 2) for name, value in parts.items()})

# %% [markdown]
# * `future`, `mask`: the target's true future (x, y, vx, vy) and which of its 80 steps exist.
# * For **every decoder layer** (deep supervision): `assign_modes` picks the one mode that
#   learns this future (hard assignment: the intention goal nearest the true endpoint);
#   `gmm_nll` is that mode's Gaussian negative log-likelihood over the valid steps, `vel` the
#   L1 of its velocities, `cls` the cross-entropy that teaches the logits which mode it was.
#   Each is averaged over the samples with a future and over the layers.
# * `aux`: the L1 of the encoder's future states of all agents (future state enhancement).
# * `total`: the weighted sum; notebook 9 writes every term out.
#
# ## Summary
# * A scene becomes one sample per agent to predict, in that agent's frame; its polylines and
#   voxels become tokens; local attention refines them; the decoder turns intention goals into
#   Gaussian-mixture trajectories; NMS keeps 6.
# * The shapes above are the contract between the notebooks: each notebook opens one stage.
#
# ## Exercises
# 1. Run the scene through `load_checkpoint("pretrained-baseline")` (the map-only row of
#    Table III): which shapes change, and why? (Hint: `config.inputs.num_lidar_tokens`.)
# 2. Pick another scene of the file. Which stage's shapes depend on the scene, and which do
#    not?
