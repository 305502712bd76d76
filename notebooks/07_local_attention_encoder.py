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
# # 7. The local-attention encoder and future state enhancement
#
# **Motivation.** An agent token should learn from the lanes, crosswalks, LiDAR voxels and
# agents around it, and they from each other. Full self-attention over $N \approx 1000$ tokens
# costs $N^2$ scores per head and layer; most of them link things 100 m apart. MGTR lets each
# token attend only to its $k$ nearest tokens.
#
# **The paper (Sec. III-B, Eq. 3).** With $\kappa(\cdot)$ the $k$ nearest tokens ($k = 32$) and
# $PE$ a positional encoding:
#
# $$ Q = F_e^{j-1} + PE(F_e^{j-1}),\quad K = \kappa(F_e^{j-1}) + PE(\kappa(F_e^{j-1})),\quad
#    V = \kappa(F_e^{j-1}),\quad F_e^j = \mathrm{MHSA}(Q, K, V) $$
#
# followed by an FFN, 6 layers. Then (Sec. III-B.2) an MLP predicts every agent's future,
# $\mathcal{T}_{scene} = \mathrm{MLP}(F_e^A) \in \mathbb{R}^{N_a \times T \times 4}$, which is
# re-encoded and fused into the agent tokens.
#
# **In the book.** The [glossary](../book/glossary.md) gives every symbol used here with its name in
# the code; rows 18, 20 and 42 of the [deviations table](../book/deviations.md) are the choices its
# code makes where the paper is silent or differs.

# %%
import inspect

import matplotlib.pyplot as plt
import numpy as np
import torch

from mgtr_ref.course import TOWN, setup

rng = setup()

# %% [markdown]
# We look inside a **trained** encoder: the shipped full model (`load_checkpoint("pretrained")`,
# the `small` preset trained on the sample town; notebook 12 shows what it predicts), on a
# sample-town scene, whose LiDAR sees cones, walkable ground and trees that the map does not.

# %%
from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.io import read_scenarios
from mgtr_ref.training import load_checkpoint

model = load_checkpoint("pretrained")
encoder, inputs = model.encoder, model.config.inputs
scene = read_scenarios(TOWN)[0]
batch = collate(scene_samples(scene, inputs), inputs)
tokens, positions, mask = encoder.tokens(batch)
print("tokens (B, N, C):", tuple(tokens.shape), " real tokens in sample 0:", int(mask[0].sum()))

# %% [markdown]
# ## κ: the k nearest tokens
# Found once per sample (3-D distance between token positions, the token itself included) and
# reused by every layer. Padded tokens are never neighbours. The shipped model is the `small`
# preset, which keeps $k = 16$ of the paper's 32 to fit 2 CPU cores (`model.config.paper()`
# has 32); the maths is the same for any $k$.

# %%
from mgtr_ref.model.local_attention import knn

print(inspect.getsource(knn))
k = encoder.config.num_neighbors
index, valid = knn(positions, mask, k)
print("neighbour index (B, N, k):", tuple(index.shape))

# %%
a, m = batch.agent_features.shape[1], batch.map_points.shape[1]
pos0 = positions[0].numpy()
queries = {"target agent": 0, "a map token": a + 5, "a LiDAR token": a + m + 7}
fig, ax = plt.subplots(figsize=(7, 7))
real = mask[0].numpy()
ax.plot(*pos0[a:a + m][real[a:a + m], :2].T, ".", color="#78909c", ms=3, label="map tokens")
ax.plot(*pos0[a + m:][real[a + m:], :2].T, "s", color="#ffb74d", ms=2.5, label="LiDAR tokens")
ax.plot(*pos0[:a][real[:a], :2].T, "^", color="k", ms=5, label="agent tokens")
for (name, q), color in zip(queries.items(), ["#d81b60", "#1e88e5", "#43a047"], strict=True):
    nbr = index[0, q][valid[0, q]].numpy()
    for j in nbr:
        ax.plot(*np.stack([pos0[q, :2], pos0[j, :2]]).T, color=color, lw=0.6, alpha=0.7)
    ax.plot(*pos0[q, :2], "o", color=color, ms=8, label=f"{name} and its {len(nbr)} neighbours")
context = np.vstack([pos0[a:][real[a:], :2], np.zeros((1, 2))])         # map, LiDAR, target
ax.set_xlim(context[:, 0].min() - 8, context[:, 0].max() + 8)            # far agents: off it
ax.set_ylim(context[:, 1].min() - 8, context[:, 1].max() + 8)
ax.set_aspect("equal")
ax.set_xlabel("x (m, target agent's frame: forward)")
ax.set_ylabel("y (m, left)")
ax.legend(fontsize=8, loc="lower left")
ax.set_title("local neighbourhoods κ, in the target agent's frame")
plt.show()

# %% [markdown]
# ## Attention over a set of allowed keys: the dense reference first
# Every attention in the model is one function: scaled dot-product attention in which each
# query sees only its allowed keys (a boolean mask), and a query with none gets zero.

# %%
from mgtr_ref.model.attention import attention_weights, masked_attention, masked_softmax

print(inspect.getsource(masked_softmax))
print(inspect.getsource(attention_weights))
print(inspect.getsource(masked_attention))

# %% [markdown]
# `dense_attention` runs one encoder layer with it on an $N \times N$ mask: all pairs of real
# tokens (global attention), or only the kNN pairs, which is exactly Eq. (3).

# %%
from mgtr_ref.model.local_attention import LocalAttentionLayer, allowed_from_knn, dense_attention

print(inspect.getsource(dense_attention))

# %% [markdown]
# ## The positional encoding PE
# Attention compares features; by itself it does not know *where* the tokens are. So a
# positional encoding of each token's $(x, y)$ in metres is added to the queries and the keys
# (not to the values: where a neighbour is decides how much it is heard, not what it says).
# The paper does not give $PE$; we use MTR's sine encoding: each coordinate $u$ fills $d/2$
# channels with sines and cosines of $2\pi u / \lambda_j$, the wavelengths $\lambda_j =
# 10000^{2\lfloor j/2 \rfloor/(d/2)}$ m running from 1 m to thousands of metres:
#
# $$ PE_{2i}(u) = \sin\!\big(2\pi u / \lambda_{2i}\big),\qquad PE_{2i+1}(u) = \cos\!\big(2\pi
#    u / \lambda_{2i}\big),\qquad PE(x, y) = [PE(y), PE(x)] \in \mathbb{R}^{d}. $$
#
# Short wavelengths tell neighbours a metre apart from each other, long ones keep far tokens
# apart without repeating. The dot product of two encodings depends on the offset between the
# positions, which is what lets a query score a key by where it is relative to itself:

# %%
from mgtr_ref.model.positional_encoding import sine_encoding

d = tokens.shape[-1]
offsets = torch.tensor([0.0, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0])
for origin in (0.0, 37.0):
    here = sine_encoding(torch.tensor([[origin, 0.0]]), d)                 # (1, d)
    there = sine_encoding(torch.stack([origin + offsets, torch.zeros(8)], 1), d)   # (8, d)
    print(f"PE({origin:4.1f} m) . PE({origin:4.1f} m + offset), offsets {offsets.tolist()}:",
          [round(float(v), 1) for v in there @ here[0]])

# %% [markdown]
# The two rows are equal: only the offset matters, not where the pair is. The product is
# largest for the same place ($d/2$) and falls fastest within the first metre, where the short
# wavelengths stop agreeing. Beyond that it no longer falls steadily: from 23.0 at 20 m it
# rises again to 24.3 at 50 m, where some middle wavelengths come back into phase. So the dot
# product ranks near against far only roughly. The attention learns its own use of the
# encoding through $W_Q$ and $W_K$.

# %% [markdown]
# ## The local layer
# The $N \times N$ mask wastes work: each row has only $k$ allowed keys. The local layer
# projects keys and values once per token and computes the same function in one of three
# forms. *Gathered*: each query's $k$ keys and values are gathered and attended to, memory
# $O(NkC)$. *Spread*: for a chunk of queries, the scores against all keys come from one matrix
# product, each query's $k$ neighbours are **picked** from them (`gather`: that is $\kappa$),
# the masked softmax runs over those $k$ only, and the weights are spread back into a matrix
# that is zero off the neighbourhoods and multiplied by the values. *Masked*: the kNN sets as
# a boolean mask in torch's fused `scaled_dot_product_attention`, which never writes the
# $N \times N$ scores to memory but has no place for our dropout on the weights. On a CPU
# products over a few hundred tokens cost less than many tiny matrix-vector products, so
# wherever it keeps no more memory than the gathered form ($N \le 2 k d_h$) the layer takes
# the masked form, or the spread one while it trains with dropout.
# On the kNN mask it must equal the dense reference.

# %%
print(inspect.getsource(LocalAttentionLayer._masked_form))
print(inspect.getsource(LocalAttentionLayer._attend_masked))
layer = encoder.layers[0]
pe = sine_encoding(positions[..., :2], tokens.shape[-1])
with torch.no_grad():
    local = layer(tokens, pe, index, valid, mask)
    dense = dense_attention(layer, tokens, pe, mask, allowed_from_knn(index, valid,
                                                                      tokens.shape[1]))
print("local equals the dense reference (to 1e-5):", bool((local - dense).abs().max() < 1e-5))

# %% [markdown]
# **How much is saved.** Attention scores per head and layer, local ($N k$) versus dense
# ($N^2$); `benchmarks/local_attention.py` measures the time and memory.

# %%
for n in (1000, 2000):
    print(f"N = {n}: local {n * 32:>9,d} scores, dense {n * n:>9,d} scores "
          f"({n // 32}x more)")

# %% [markdown]
# ## Attention weights
# The weights of the target agent over its neighbours, in the first and in the last layer of
# the trained encoder (mean over the heads), each neighbour drawn as its kind. An untrained
# layer spreads them almost evenly (about $1/k$ each). In the trained one the target's first
# layer gives the largest weight to its own token (about three times the even share: the
# tokens only know themselves yet); by the last layer, once every token carries what its own
# neighbours told it, its weight has moved to the map and LiDAR tokens ahead of it (the largest
# about twice the even share), and little is left on itself.

# %%
with torch.no_grad():
    x, per_layer = tokens, []
    for enc_layer in encoder.layers:                                       # as forward does
        per_layer.append(enc_layer.attention_weights(x, pe, index, valid)[0, 0].mean(0).numpy())
        x = enc_layer(x, pe, index, valid, mask)
nbr = index[0, 0].numpy()
kind = np.where(nbr < a, "agent", np.where(nbr < a + m, "map", "LiDAR"))
top = max(w.max() for w in per_layer)
fig, axes = plt.subplots(1, 2, figsize=(12, 5), sharex=True, sharey=True)
for ax, j in zip(axes, (0, len(per_layer) - 1), strict=True):
    w = per_layer[j]
    for name, marker in (("agent", "^"), ("map", "o"), ("LiDAR", "s")):
        sel = kind == name
        sc = ax.scatter(*pos0[nbr[sel], :2].T, c=w[sel], s=300 * w[sel] / top + 10,
                        marker=marker, cmap="viridis", vmin=0, vmax=top, label=f"{name} token")
    ax.plot(0, 0, "*", color="#d81b60", ms=14, label="target agent")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, target agent's frame)")
    ax.set_title(f"layer {j + 1} of {len(per_layer)}: largest weight {w.max():.2f}")
axes[0].set_ylabel("y (m)")
axes[0].legend(fontsize=8, loc="best")
fig.colorbar(sc, ax=axes, label="attention weight (mean over heads)")
plt.show()
print("weights sum to one over the neighbours:", all(np.isclose(w.sum(), 1.0) for w in per_layer))
print(f"uniform would be {1 / len(nbr):.3f}; largest weight per layer:",
      [round(float(w.max()), 3) for w in per_layer])
print("neighbours by kind:", {name: int((kind == name).sum()) for name in ("agent", "map", "LiDAR")})

# %% [markdown]
# ## Future state enhancement
# After the encoder, every agent's future (80 steps of x, y, vx, vy) is predicted from its
# token, encoded as a polyline and fused back. The L1 loss against the true futures is an
# auxiliary training loss.

# %%
from mgtr_ref.model.future_state import FutureStateEnhancement, future_state_loss

print(inspect.getsource(FutureStateEnhancement.forward))
with torch.no_grad():
    out = encoder(batch)
loss = future_state_loss(out.future_states, batch.agent_future, batch.agent_future_mask,
                         batch.agent_token_mask)
print("future states (B, A, T, 4):", tuple(out.future_states.shape),
      " future-aware agent tokens (B, A, C):", tuple(out.agent_tokens.shape))
from mgtr_ref.model.encoder import MGTREncoder

with torch.no_grad():
    torch.manual_seed(0)
    untrained = MGTREncoder(inputs, model.config.encoder).eval()(batch)
before = future_state_loss(untrained.future_states, batch.agent_future,
                           batch.agent_future_mask, batch.agent_token_mask)
print(f"L1 future loss on this scene: untrained {before.item():.1f}, trained {loss.item():.1f}")

# %% [markdown]
# ## Implement it
# Now write the encoder's attention and its positional encoding yourself. Each cell below holds a stub with its docstring and
# shapes: fill in its body and run the cell. `check_code` runs your function and the
# package's on the same random inputs, a few kinds of case each, and says whether they
# agree or what differs (an error, the kind of result, the shape, the values, the case
# where they differ, the gradient), never the package's values. As committed the stubs
# are empty, so the checks say so.

# %% [markdown]
# **07.i1**: masked softmax.

# %%
from mgtr_ref.implement import check_code


def masked_softmax(scores, valid):
    """Softmax over the last dim of the allowed keys only: scores (..., Q, S), valid
    (..., Q, S) bool -> (..., Q, S); a query with no allowed key gets all zeros.
    (torch)"""
    ...  # your code here


check_code("07.i1", masked_softmax)

# %% [markdown]
# **07.i2**: one head of k-nearest-neighbour attention (Eq. 3).

# %%
def knn_attention_head(q, k, v, index, valid):
    """Each token attends to its K neighbours only: q, k, v (N, d); index (N, K) the
    neighbours' rows; valid (N, K) bool -> (N, d): softmax over the valid neighbours
    of q . k / sqrt(d), times their v. (torch)"""
    ...  # your code here


check_code("07.i2", knn_attention_head)

# %% [markdown]
# **07.i3**: the sine positional encoding.

# %%
def sine_encoding(xy, dim):
    """(..., 2) positions in metres -> (..., dim), dim divisible by 4: for y then x, dim/2
    channels alternating sin and cos of 2 pi p / 10000^(2 floor(j/2) / (dim/2)),
    j = 0 .. dim/2 - 1, the sines at even j and the cosines at odd j; [PE(y), PE(x)].
    (torch)"""
    ...  # your code here


check_code("07.i3", sine_encoding)

# %% [markdown]
# ## Summary
# * Each token attends to its $k$ nearest tokens, $Nk$ weights instead of $N^2$; the layer
#   computes them in the form that is cheaper and keeps no more memory ($O(NkC)$ at most).
# * One masked softmax serves every attention; the local layer picks the $k$ neighbours'
#   scores, weights their values, and equals the dense masked reference on the same
#   neighbourhoods.
# * Future state enhancement predicts all agents' futures, re-encodes them and fuses them into
#   the agent tokens; its L1 loss supervises it.
#
# ## Exercises
# 1. Set `k` to the number of tokens: the local layer becomes global attention. Check it against
#    `dense_attention(layer, tokens, pe, mask)`.
# 2. Why is κ computed once rather than in every layer? What would change if it used the
#    refined token features instead of positions?
# 3. Take the LiDAR token of the batch's first sample that lies farthest from the target
#    (`positions`, and its row of `index` from the cell that calls `knn`). Of what kinds
#    (agent, map, LiDAR) are its k neighbours, and how far away are they?
