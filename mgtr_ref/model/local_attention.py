"""Local multi-head self-attention over k nearest tokens, Eq. (3) (paper Sec. III-B.1).

.. math::
    Q = F + PE(F),\\quad K = \\kappa(F) + PE(\\kappa(F)),\\quad V = \\kappa(F),\\quad
    F' = \\mathrm{MHSA}(Q, K, V)

``κ`` returns, for every token, its ``k`` nearest valid tokens (3-D distance between token
positions, the token itself included), found once per scene (``knn``) and used by all layers.
Each query attends only to its neighbours. Keys and values are projected once per token, and
one function is computed in one of three ways, chosen by size and by dropout:

* **masked** (``_attend_masked``): all queries against all ``N`` keys in torch's fused
  ``scaled_dot_product_attention`` kernel, with the neighbourhoods as a boolean (B, N, N)
  mask (``neighbour_mask``, built once per scene). The kernel never writes the N × N scores
  to memory and its backward needs no scatter; it has no place for our dropout on the
  attention weights, so it is taken whenever no such dropout is active (inference, and
  training with ``dropout = 0`` as the Table III protocols do).
* **spread** (``_attend_spread``), when training with dropout: for a chunk of queries, the
  scores ``q·k`` against all ``N`` keys come from one matrix product and the ``k`` of ``κ``
  are picked from them; after the softmax over those ``k`` (and the dropout), the weights are
  spread back into a (chunk × N) matrix that is zero off the neighbourhoods and multiplied by
  all values, ``Σ_κ w·v``. It keeps O(N·N·h) for the backward pass.
* **gathered** (``_attend_gathered``): each query's ``k`` keys and values are gathered and
  attended to, a matrix-vector product per query; it keeps O(N·k·C).

On CPU the N² products of the first two over a few hundred or thousand tokens cost less than
the gathers, the many tiny products and the scatter-adds of the gathered form's backward pass
(``laptop`` sizes, B = 16, N = 400, forward + backward of one layer's attention: masked 31 ms,
spread 53 ms, gathered 183 ms; ``paper`` sizes, B = 2, N = 2,000: 183, 259 and 319 ms), so they
are used while they keep no more memory, ``N·h ≤ 2·k·C``, i.e. ``N ≤ 2·k·d_h`` (1,024 tokens
for the ``laptop`` preset, 2,048 for ``paper``). ``knn`` works on chunks of queries, so its
distance matrix is O(chunk·N).

Each layer is post-norm, as in MTR: ``x = LN(x + MHSA)``, ``x = LN(x + FFN(x))``. Padded tokens
are never attended to and stay zero.

``dense_attention`` is an exact O(N²) reference with the same weights: with ``allowed`` from
the kNN sets it must equal the local layer (tested); with ``allowed=None`` it is global
masked attention (the benchmark's dense baseline).

Taught in notebook 07 (``notebooks/07_local_attention_encoder.ipynb``).

Deviations from the paper: MTR's k = 16 becomes the paper's k = 32; all else as MTR.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from mgtr_ref.model.attention import (attention_weights, masked_attention, masked_softmax,
                                      merge_heads, split_heads)
from mgtr_ref.model.dropout import Dropout


def distances(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Euclidean distances (..., M, D), (..., N, D) -> (..., M, N), each computed directly.

    ``torch.cdist``'s default turns this into a matrix product (|a|² + |b|² - 2a·b) once
    there are more than 25 rows. That loses digits to cancellation at tens of metres, so
    near-equal distances swap order, and on CPU we measured the product's rounding to differ
    between processes (about 1 in 12 first calls): the kNN sets, the θ/η memberships and so
    the trained weights of one seed then differed between runs."""
    return torch.cdist(a, b, compute_mode="donot_use_mm_for_euclid_dist")


def smallest(d: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``k`` smallest of non-negative float32 ``d`` (..., N) along the last axis, ties
    going to the lower index: (values, indices), each (..., k), nearest first.

    Exact distances tie often (map points lie on a lattice, tokens of two granularities share
    a centre), and ``topk`` alone breaks ties by where they sit in memory, so extra padding
    would change the neighbourhoods. Non-negative floats order as their bit patterns, so the
    key (bits << 32) | index orders by distance, then by index, with no rounding; sorted, so
    the attention also sums the neighbours in one order."""
    bits = d.float().contiguous().view(torch.int32).to(torch.int64)
    order = torch.arange(d.shape[-1], device=d.device)
    index = ((bits << 32) | order).topk(k, largest=False).indices
    return d.gather(-1, index), index


def knn(positions: torch.Tensor, mask: torch.Tensor, k: int, chunk: int = 1024):
    """k nearest valid tokens of every token (itself included).

    Args: positions (B, N, 3), mask (B, N) bool.
    Returns: index (B, N, k') long and valid (B, N, k') bool, k' = min(k, N); padded queries
    and missing neighbours are invalid (their index is 0).
    """
    b, n, _ = positions.shape
    k = min(k, n)
    index = torch.zeros(b, n, k, dtype=torch.long, device=positions.device)
    dist = torch.full((b, n, k), float("inf"), device=positions.device)
    for start in range(0, n, chunk):  # chunks of queries bound the distance matrix
        d = distances(positions[:, start: start + chunk].float(), positions.float())  # (B, c, N)
        d = d.masked_fill(~mask[:, None, :], float("inf"))
        near = smallest(d, k)
        dist[:, start: start + chunk], index[:, start: start + chunk] = near
    valid = torch.isfinite(dist) & mask[..., None]
    return index.masked_fill(~valid, 0), valid


def gather_tokens(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """(B, N, C) tokens, (B, N, k) indices -> (B, N, k, C) neighbour tokens."""
    b, n, k = index.shape
    offset = torch.arange(b, device=index.device)[:, None, None] * x.shape[1]
    flat = x.reshape(b * x.shape[1], -1).index_select(0, (index + offset).reshape(-1))
    return flat.view(b, n, k, x.shape[-1])


class LocalAttentionLayer(nn.Module):
    """One encoder layer: local MHSA of Eq. (3), then a feed-forward network (post-norm)."""

    def __init__(self, d_model: int, num_heads: int, ffn_dim: int, dropout: float):
        super().__init__()
        assert d_model % num_heads == 0, (d_model, num_heads)
        self.h, self.dh = num_heads, d_model // num_heads
        self.q, self.k, self.v = (nn.Linear(d_model, d_model) for _ in range(3))
        self.o = nn.Linear(d_model, d_model)
        self.ffn = nn.Sequential(nn.Linear(d_model, ffn_dim), nn.ReLU(), Dropout(dropout),
                                 nn.Linear(ffn_dim, d_model))
        self.norm1, self.norm2 = nn.LayerNorm(d_model), nn.LayerNorm(d_model)
        self.drop = Dropout(dropout)

    def _finish(self, x, attended, token_mask):
        x = self.norm1(x + self.drop(self.o(attended)))            # (B, N, C)
        x = self.norm2(x + self.drop(self.ffn(x)))
        return x * token_mask[..., None]

    def _attend(self, q, k, v, index, valid):
        """Queries (B, h, c, dh) over their neighbours -> (B, c, C), in the form that is
        cheaper and keeps no more memory (module docstring).

        k, v: (B, h, N, dh) keys and values of all tokens; index, valid: (B, c, k)
        neighbourhoods of the c queries."""
        if k.shape[2] <= 2 * index.shape[-1] * self.dh:
            return self._attend_spread(q, k, v, index, valid)
        return self._attend_gathered(q, k, v, index, valid)

    def _attend_spread(self, q, k, v, index, valid):
        """``_attend`` from one product q·K: the k scores picked, their weights spread."""
        index = index[:, None].expand(-1, self.h, -1, -1)                      # (B, h, c, k)
        scores = (q @ k.transpose(-1, -2)).gather(-1, index)                   # κ(q·K) (B,h,c,k)
        weights = self.drop(masked_softmax(scores / math.sqrt(self.dh), valid[:, None]))
        spread = torch.zeros(q.shape[:3] + k.shape[2:3], dtype=v.dtype, device=v.device)
        spread = spread.scatter_add(-1, index, weights.to(v.dtype))            # (B, h, c, N)
        return merge_heads(spread @ v)                                         # Σ_κ w·V (B,c,C)

    def _attend_gathered(self, q, k, v, index, valid):
        """``_attend`` from each query's gathered keys and values, O(N·k·C) (and the
        formulation before the spread one, the benchmark's reference)."""
        b, c, kn = index.shape
        n = k.shape[2]
        k_rows = k.reshape(b * self.h * n, self.dh)                            # (B·h·N, dh)
        v_rows = v.reshape(b * self.h * n, self.dh)
        offset = torch.arange(b * self.h, device=index.device).view(b, self.h, 1, 1) * n
        rows = (index[:, None] + offset).reshape(-1)                          # (B·h·c·k,)
        keys = k_rows.index_select(0, rows).view(b, self.h, c, kn, self.dh)   # κ(K)
        values = v_rows.index_select(0, rows).view(b, self.h, c, kn, self.dh)  # κ(V)
        out = masked_attention(q[..., None, :], keys, values, valid[:, None, :, None, :],
                               self.drop)                                     # (B, h, c, 1, dh)
        return merge_heads(out.squeeze(-2))                                   # (B, c, C)

    def forward(self, x, pe, index, valid, token_mask, chunk: int = 256, allowed=None):
        """x, pe (B, N, C); index, valid (B, N, k) from ``knn``; token_mask (B, N); allowed:
        ``neighbour_mask(index, valid, N)`` if the caller has it (the encoder builds it once
        for all layers), else built here when the masked form needs it.

        The spread and gathered forms process the queries ``chunk`` at a time, so that the
        scores of one chunk bound the memory that is not kept for the backward pass."""
        b, n, _ = x.shape
        q = split_heads(self.q(x + pe), self.h)                          # Q = F + PE(F)
        k = split_heads(self.k(x + pe), self.h)                          # K before κ (B,h,N,dh)
        v = split_heads(self.v(x), self.h)                               # V before κ
        if self._masked_form(n, index.shape[-1]):
            if allowed is None:
                allowed = neighbour_mask(index, valid, n)
            attended = self._attend_masked(q, k, v, allowed, valid)      # (B, N, C)
        else:
            attended = torch.cat([self._attend(q[:, :, s: s + chunk], k, v,
                                               index[:, s: s + chunk], valid[:, s: s + chunk])
                                  for s in range(0, n, chunk)], 1)       # (B, N, C)
        return self._finish(x, attended, token_mask)

    def _masked_form(self, n: int, k: int) -> bool:
        """Whether ``_attend_masked`` computes this layer: no dropout on the weights (the
        fused kernel has no place for ours) and ``N ≤ 2·k·d_h``, where its N² scores cost
        less than the other forms (module docstring)."""
        dropping = self.training and self.drop.p > 0
        return not dropping and n <= 2 * k * self.dh

    def _attend_masked(self, q, k, v, allowed, valid):
        """All N queries at once (B, h, N, dh) over the keys ``allowed`` (B, N, N) lets them
        see, in ``scaled_dot_product_attention``'s fused kernel -> (B, N, C). Each query's
        row of ``allowed`` holds its neighbours, plus the query itself where it has none (so
        that no row is empty: some kernels return NaN there); those rows are zeroed after."""
        out = nn.functional.scaled_dot_product_attention(q, k, v,
                                                         attn_mask=allowed[:, None])  # (B,h,N,dh)
        return merge_heads(out) * valid.any(-1, keepdim=True)            # (B, N, C)

    def attention_weights(self, x, pe, index, valid) -> torch.Tensor:
        """(B, N, heads, k) attention of every token over its neighbours (for pictures)."""
        b, n, _ = x.shape
        q = split_heads(self.q(x + pe), self.h)                              # (B, h, N, dh)
        keys = gather_tokens(self.k(x + pe), index).view(b, n, -1, self.h, self.dh)
        keys = keys.permute(0, 3, 1, 2, 4)                                   # (B, h, N, k, dh)
        w = attention_weights(q[..., None, :], keys, valid[:, None, :, None, :])  # (B,h,N,1,k)
        return w.squeeze(-2).transpose(1, 2)


def allowed_from_knn(index: torch.Tensor, valid: torch.Tensor, n: int) -> torch.Tensor:
    """(B, N, k) neighbourhoods -> (B, N, N) bool matrix of allowed (query, key) pairs.

    Counted, not overwritten: missing neighbours share index 0 with what may be a real one."""
    count = torch.zeros(index.shape[0], index.shape[1], n, dtype=torch.int32,
                        device=index.device)
    return count.scatter_add_(2, index, valid.int()) > 0


def neighbour_mask(index: torch.Tensor, valid: torch.Tensor, n: int) -> torch.Tensor:
    """κ of Eq. (3) as the (B, N, N) bool attention mask of ``_attend_masked``, from the
    (B, N, k) neighbourhoods: the allowed pairs, and the diagonal for queries without any
    valid neighbour (padding)."""
    allowed = allowed_from_knn(index, valid, n)
    lonely = ~valid.any(-1)                                                   # (B, N)
    eye = torch.eye(n, dtype=torch.bool, device=index.device)                 # (N, N)
    return allowed | (eye & lonely[..., None])


def dense_attention(layer: LocalAttentionLayer, x, pe, token_mask, allowed=None):
    """The same layer computed densely, O(N²): over ``allowed`` pairs, or all valid tokens."""
    if allowed is None:
        allowed = token_mask[:, None, :] & token_mask[:, :, None]
    q = split_heads(layer.q(x + pe), layer.h)                               # (B, h, N, dh)
    k = split_heads(layer.k(x + pe), layer.h)
    v = split_heads(layer.v(x), layer.h)
    attended = merge_heads(masked_attention(q, k, v, allowed[:, None], layer.drop))  # (B,N,C)
    return layer._finish(x, attended, token_mask)
