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

Deviations from the paper: LayerNorm instead of MTR's BatchNorm in the MLPs, so that a
sample's tokens never depend on the other samples of its batch or on padding
(``book/deviations.md``).
"""
from __future__ import annotations

import torch
from torch import nn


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


class PolylineEncoder(nn.Module):
    """(..., N, C_in) points with (..., N) mask -> (..., C_out) token (module docstring)."""

    def __init__(self, in_dim: int, hidden: int, out_dim: int, pre_layers: int = 1):
        super().__init__()
        self.pre = mlp([in_dim] + [hidden] * pre_layers)
        self.post = mlp([2 * hidden, hidden, hidden])
        self.out = mlp([hidden, hidden, out_dim], final_activation=False)

    def forward(self, points: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        x = self.pre(points)                                        # (..., N, h)
        pooled = masked_max(x, mask)                                # (..., h)
        x = torch.cat([x, pooled[..., None, :].expand_as(x)], -1)   # (..., N, 2h)
        x = masked_max(self.post(x), mask)                          # (..., h)
        token = self.out(x)                                         # (..., C_out)
        return token * mask.any(-1, keepdim=True)                   # zero for empty polylines
