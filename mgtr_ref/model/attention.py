"""Masked scaled dot-product attention: the one attention function of the encoder and decoder.

Every attention in MGTR (the local self-attention of Eq. 3, its dense reference, and the
decoder's cross-attention of Eq. 6) is the same computation over a set of allowed keys:

.. math::
    \\mathrm{Attn}(Q, K, V; \\mathcal A)_i = \\sum_{j \\in \\mathcal A_i}
        \\frac{\\exp(q_i \\cdot k_j / \\sqrt{d_h})}
              {\\sum_{j' \\in \\mathcal A_i} \\exp(q_i \\cdot k_{j'} / \\sqrt{d_h})}\\, v_j

where ``𝒜_i`` is the set of keys query ``i`` may see (``valid``). A query with no allowed key
gets zero output (instead of the NaN of a softmax over nothing): padded tokens and agents
without context stay zero. Heads are split off the channel axis before the call
(``split_heads``) and merged back after it (``merge_heads``).

Shape letters: ``Q`` queries, ``S`` keys, ``h`` heads, ``d_h`` channels per head, ``...`` any
leading axes (batch, heads, chunks).

Taught in notebook 07 (``notebooks/07_local_attention_encoder.ipynb``).

Deviations from the paper: none (standard multi-head attention, Vaswani et al. 2017).
"""
from __future__ import annotations

import math

import torch
from torch import nn


def split_heads(x: torch.Tensor, heads: int) -> torch.Tensor:
    """(B, X, C) -> (B, h, X, C/h)."""
    b, n, c = x.shape
    return x.view(b, n, heads, c // heads).transpose(1, 2)


def merge_heads(x: torch.Tensor) -> torch.Tensor:
    """(B, h, X, d_h) -> (B, X, h·d_h)."""
    b, h, n, dh = x.shape
    return x.transpose(1, 2).reshape(b, n, h * dh)


def masked_softmax(scores: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Softmax of scores (..., Q, S) over the allowed keys (``valid`` broadcastable to it);
    rows without an allowed key are all zero."""
    scores = scores.masked_fill(~valid, float("-inf"))
    return torch.softmax(scores, -1).nan_to_num(0.0)                         # empty rows -> 0


def attention_weights(q: torch.Tensor, k: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Softmax weights over the allowed keys: q (..., Q, d_h), k (..., S, d_h), valid
    broadcastable to (..., Q, S) -> (..., Q, S); rows without an allowed key are all zero."""
    scores = q @ k.transpose(-1, -2) / math.sqrt(q.shape[-1])                 # (..., Q, S)
    return masked_softmax(scores, valid)


def masked_attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, valid: torch.Tensor,
                     dropout: nn.Module | None = None) -> torch.Tensor:
    """q (..., Q, d_h), k and v (..., S, d_h), valid (..., Q, S) -> (..., Q, d_h)."""
    weights = attention_weights(q, k, valid)                                 # (..., Q, S)
    if dropout is not None:
        weights = dropout(weights)
    return weights @ v
