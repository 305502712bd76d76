"""Sine positional encoding PE(·) of Eq. (3) (paper Sec. III-B.1), on token x, y in metres.

MGTR adds a positional encoding to queries and keys; the paper does not define it, so we use
MTR's (DAB-DETR style): each coordinate ``u`` in metres gives ``d/2`` channels

.. math:: PE_{2j}(u) = \\sin(2\\pi u / 10000^{2j/(d/2)}),\\quad
          PE_{2j+1}(u) = \\cos(2\\pi u / 10000^{2j/(d/2)})

and the encoding is ``[PE(y), PE(x)]`` (``d`` channels).

Taught in notebook 07 (``notebooks/07_local_attention_encoder.ipynb``).

Deviations from the paper: the paper gives no formula; this is MTR's (``book/deviations.md``).
"""
from __future__ import annotations

import math

import torch


def sine_encoding(xy: torch.Tensor, dim: int, temperature: float = 10000.0) -> torch.Tensor:
    """(..., 2) positions in metres -> (..., dim) encoding; ``dim`` divisible by 4."""
    assert dim % 4 == 0, dim
    half = dim // 2
    j = torch.arange(half, dtype=torch.float32, device=xy.device)
    freq = temperature ** (2 * torch.div(j, 2, rounding_mode="floor") / half)  # (half,)
    angles = xy[..., None].float() * 2 * math.pi / freq                         # (..., 2, half)
    enc = torch.stack([angles[..., 0::2].sin(), angles[..., 1::2].cos()], -1).flatten(-2)
    return torch.cat([enc[..., 1, :], enc[..., 0, :]], -1)                      # [PE(y), PE(x)]
