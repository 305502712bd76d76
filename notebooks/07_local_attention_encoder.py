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

# %%
import inspect

import matplotlib.pyplot as plt
import numpy as np
import torch

from mgtr_ref.utils import seed_everything

rng = seed_everything(0)

# %%
from mgtr_ref.inputs import config as input_config
from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.io import read_scenarios
from mgtr_ref.model import config as model_config
from mgtr_ref.model.encoder import MGTREncoder

scene = read_scenarios("../data_samples/handmade_intersection.tfrecord")[0]
inputs = input_config.laptop()
batch = collate(scene_samples(scene, inputs), inputs)
encoder = MGTREncoder(inputs, model_config.laptop()).eval()
tokens, positions, mask = encoder.tokens(batch)
print("tokens (B, N, C):", tuple(tokens.shape), " real tokens in sample 0:", int(mask[0].sum()))

# %% [markdown]
# ## κ: the k nearest tokens
# Found once per sample (3-D distance between token positions, the token itself included) and
# reused by every layer. Padded tokens are never neighbours. This notebook runs the `laptop`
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
ax.plot(*pos0[a:a + m][real[a:a + m], :2].T, ".", color="0.8", ms=3, label="map tokens")
ax.plot(*pos0[a + m:][real[a + m:], :2].T, "s", color="0.85", ms=2, label="LiDAR tokens")
ax.plot(*pos0[:a][real[:a], :2].T, "^", color="0.5", ms=5, label="agent tokens")
for (name, q), color in zip(queries.items(), ["#d81b60", "#1e88e5", "#43a047"], strict=True):
    nbr = index[0, q][valid[0, q]].numpy()
    for j in nbr:
        ax.plot(*np.stack([pos0[q, :2], pos0[j, :2]]).T, color=color, lw=0.6, alpha=0.7)
    ax.plot(*pos0[q, :2], "o", color=color, ms=8, label=f"{name} and its {len(nbr)} neighbours")
ax.set_aspect("equal")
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
# ## The local layer
# The $N \times N$ mask wastes work: each row has only $k$ allowed keys. The local layer
# projects keys and values once per token and computes the same function in one of two forms.
# *Gathered*: each query's $k$ keys and values are gathered and attended to, memory $O(NkC)$.
# *Spread*: for a chunk of queries, the scores against all keys come from one matrix product,
# each query's $k$ neighbours are **picked** from them (`gather`: that is $\kappa$), the
# masked softmax runs over those $k$ only, and the weights are spread back into a matrix that
# is zero off the neighbourhoods and multiplied by the values. On a CPU two products over a
# few hundred tokens cost less than many tiny matrix-vector products, so the layer takes the
# spread form wherever it keeps no more memory than the gathered one ($N \le 2 k d_h$).
# On the kNN mask it must equal the dense reference.

# %%
from mgtr_ref.model.positional_encoding import sine_encoding

print(inspect.getsource(LocalAttentionLayer._attend))
print(inspect.getsource(LocalAttentionLayer._attend_spread))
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
# The weights of the target agent over its neighbours in the first layer (this encoder is
# *untrained*: the weights only show the mechanism; training arrives with the decoder).

# %%
with torch.no_grad():
    weights = layer.attention_weights(tokens, pe, index, valid)        # (B, N, heads, k)
w = weights[0, 0].mean(0).numpy()                                        # mean over heads
nbr = index[0, 0].numpy()
fig, ax = plt.subplots(figsize=(6, 5))
sc = ax.scatter(*pos0[nbr, :2].T, c=w, s=60 * w / w.max() + 5, cmap="viridis")
ax.plot(0, 0, "o", color="#d81b60", ms=9)
plt.colorbar(sc, label="attention weight (mean over heads)")
ax.set_aspect("equal")
ax.set_title("target agent's attention over its neighbours (layer 1, untrained)")
plt.show()
print("weights sum to one over the neighbours:", np.isclose(w.sum(), 1.0))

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
print(f"untrained L1 future loss: {loss.item():.1f}")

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
# 3. Which neighbours does a LiDAR token at the edge of the scene get?
