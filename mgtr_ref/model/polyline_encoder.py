"""The PointNet-like polyline encoder of Eq. (1): F = φ(MLP(Γ(P))) (paper Sec. III-A.1).

Agent histories and map polylines are sets of points (time steps or map points) with a mask.
Following MTR's design, the encoder

1. maps every valid point through a shared MLP,
2. max-pools over the polyline's points (φ) and appends the pooled vector to every point,
3. maps the result through a second shared MLP and max-pools again,
4. projects to the token width ``C`` with an output MLP.

Only valid points take part: padded points are excluded from both max-pools, so adding
padding changes nothing, and a polyline without a valid point gives a zero token. Max-pooling
makes the output independent of the order of the points.

``PolylineEncoder.forward`` computes exactly this function only where it can be non-zero
(non-empty polylines, up to their last valid point) and applies the pooled half of the
second MLP's first layer once per polyline, pooling the ReLUs' non-negative outputs by a
product with the mask (``max_of_nonnegative``); ``PolylineEncoder.reference`` is the plain
computation, kept for tests and benchmarks.

Taught in notebook 03 (``notebooks/03_polylines.ipynb``).

Deviations from the paper: LayerNorm instead of MTR's BatchNorm in the MLPs, so that a
sample's tokens never depend on the other samples of its batch or on padding
(``book/deviations.md``).
"""
from __future__ import annotations

import torch
from torch import nn

from mgtr_ref.model.shapes import bucket, pad_rows


def mlp(sizes: list[int], final_activation: bool = True) -> nn.Sequential:
    """Linear -> LayerNorm -> ReLU per hidden layer; the last layer plain unless asked."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        last = i == len(sizes) - 2
        layers.append(nn.Linear(a, b))
        if not last or final_activation:
            layers += [nn.LayerNorm(b), nn.ReLU()]
    return nn.Sequential(*layers)


def masked_max(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Max over dim -2 of valid entries: (..., N, C), (..., N) -> (..., C); 0 if none valid."""
    filled = x.masked_fill(~mask[..., None], float("-inf"))
    pooled = filled.max(dim=-2).values
    return torch.where(mask.any(-1, keepdim=True), pooled, torch.zeros_like(pooled))


def max_of_nonnegative(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``masked_max`` of an ``x`` known to be >= 0 (a ReLU's output), in fewer passes over
    memory: padded entries are multiplied by 0 instead of filled with -inf, which changes no
    maximum (every valid entry is >= 0) and gives 0 where no entry is valid. Equal to
    ``masked_max`` bit for bit, gradients included: where a 0 ties with padding, the
    gradient reaching either is 0 (a ReLU passes none at 0, the mask none to padding)."""
    return (x * mask[..., None]).max(dim=-2).values


class PolylineEncoder(nn.Module):
    """(..., N, C_in) points with (..., N) mask -> (..., C_out) token (module docstring)."""

    def __init__(self, in_dim: int, hidden: int, out_dim: int, pre_layers: int = 1):
        super().__init__()
        self.pre = mlp([in_dim] + [hidden] * pre_layers)
        self.post = mlp([2 * hidden, hidden, hidden])
        self.out = mlp([hidden, hidden, out_dim], final_activation=False)

    def reference(self, points: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Steps 1-4 of the module docstring as written, on every polyline and point."""
        x = self.pre(points)                                        # (..., N, h)
        pooled = masked_max(x, mask)                                # (..., h)
        x = torch.cat([x, pooled[..., None, :].expand_as(x)], -1)   # (..., N, 2h)
        x = masked_max(self.post(x), mask)                          # (..., h)
        token = self.out(x)                                         # (..., C_out)
        return token * mask.any(-1, keepdim=True)                   # zero for empty polylines

    def forward(self, points: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """The same function as ``reference``, computed only where it can be non-zero: on
        polylines with a valid point, up to the last point any of them has, and with the
        first post layer split, ``W [x, p] = W_x x + W_p p``, so the pooled half is applied
        once per polyline instead of once per point. The rows are padded to a bucket
        (``mgtr_ref.model.shapes``) and the padding cut off again."""
        rows = mask.any(-1)                                         # (...,) non-empty
        pts, m = points[rows], mask[rows]                           # (R, N, C_in), (R, N)
        if len(pts):
            last = int(m.any(0).nonzero().max()) + 1                # points beyond: all padding
            pts, m = pts[:, :last], m[:, :last]
        r = len(pts)                          # R' = bucket(R) rows, so shapes repeat (shapes.py)
        pts, m = pad_rows(pts, bucket(r)), pad_rows(m, bucket(r))   # (R', N', C_in), (R', N')
        x = self.pre(pts)                                           # (R', N', h), >= 0
        pooled = max_of_nonnegative(x, m)                           # (R', h)
        first, h = self.post[0], x.shape[-1]
        y = (nn.functional.linear(x, first.weight[:, :h])           # W_x x + (W_p p + b)
             + nn.functional.linear(pooled, first.weight[:, h:], first.bias)[:, None])
        y = max_of_nonnegative(self.post[1:](y), m)                 # (R', h)
        token = self.out(y)[:r]                                     # (R, C_out) padding cut
        out = token.new_zeros(rows.shape + token.shape[-1:])        # (..., C_out)
        return out.index_put((rows.nonzero(as_tuple=True)), token)
