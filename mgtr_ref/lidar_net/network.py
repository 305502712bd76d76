"""A small voxel segmentation network, our stand-in for LidarMultiNet (paper Sec. III-A.2, IV-B).

The paper takes ``C_l = 32`` voxel features from an intermediate layer of a frozen, pretrained
LiDAR segmentation network. Ours is a pillar + height design that runs on a laptop CPU:

1. **Voxel encoder.** Each non-empty voxel's statistics ``s_v`` (``voxelize``, S = 23) and the
   one-hot of its height bin go through an MLP: ``h_v = MLP([s_v, onehot(k_v)])``, (V, 32).
2. **Bird's-eye view.** A linear map of ``h_v`` (16 channels) is max-pooled into 0.8 m BEV
   cells (2 x 2 pillars, every height): (B, 16, H, W), cropped to the occupied cells.
3. **BEV U-Net** (0.8, 1.6 and 3.2 m with 16, 48 and 64 channels, 3 x 3 convolutions and
   ReLU; a dilated convolution at 3.2 m): context of about 30 m around every cell,
   (B, 16, H, W).
4. **Voxel head.** Each voxel reads its cell's context ``c_v`` and the last hidden layer is
   ``f_v = MLP([h_v, c_v])``, (V, 32): **the 32 features the paper's ``V`` starts with**;
   a linear layer turns ``f_v`` into scores over Waymo's 22 classes, (V, 22).
5. **Point head** (segmentation per point, for training and scoring): each point's class
   scores come from ``MLP([f_v, p_n])`` with ``p_n`` its 5 point statistics, (N, 22), so that
   a thin lane marker or a kerb face inside a 0.4 m voxel can differ from the rest of it.

Shapes: ``V`` voxels of all sweeps of a batch, ``B`` sweeps, ``C = 32`` channels.

Taught in notebook 05b (``notebooks/05b_lidar_extractor.ipynb``).

Deviations from the paper: our own network (LidarMultiNet's weights are not available here),
trained on simulated sweeps (``book/deviations.md``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from mgtr_ref.lidar_net.voxelize import (NUM_CLASSES, NUM_POINT_STATS, NUM_STATS, VoxelGrid,
                                         Voxels)


@dataclass(frozen=True)
class SegNetConfig:
    """Widths of the segmentation network (the grid is ``VoxelGrid``)."""

    features: int = 32       # C_l, the last hidden layer's width (Sec. IV-B: 32)
    bev: tuple[int, int, int] = (16, 48, 64)  # U-Net channels at 0.8, 1.6, 3.2 m (ours)
    classes: int = NUM_CLASSES  # Waymo's 22 segmentation classes


def _conv(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    """3 x 3 convolution and ReLU. No normalisation layer: statistics over a grid would depend
    on how much of it is empty, which differs between training crops and whole sweeps."""
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, padding=dilation, dilation=dilation),
                         nn.ReLU(inplace=True))


class BEVUNet(nn.Module):
    """(B, c1, H, W) at 0.8 m -> (B, c1, H, W) with context from 1.6 and 3.2 m (H, W % 4 == 0)."""

    def __init__(self, c1: int, c2: int, c3: int):
        super().__init__()
        self.enc1 = _conv(c1, c1)
        self.enc2 = nn.Sequential(_conv(c1, c2, stride=2), _conv(c2, c2))
        self.enc3 = nn.Sequential(_conv(c2, c3, stride=2), _conv(c3, c3, dilation=2))
        self.dec2 = _conv(c3 + c2, c2)
        self.dec1 = _conv(c2 + c1, c1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        e1 = self.enc1(x)                                                  # (B, c1, H, W)
        e2 = self.enc2(e1)                                                 # (B, c2, H/2, W/2)
        e3 = self.enc3(e2)                                                 # (B, c3, H/4, W/4)
        d2 = self.dec2(torch.cat([F.interpolate(e3, scale_factor=2.0), e2], 1))  # (B, c2, ..)
        return self.dec1(torch.cat([F.interpolate(d2, scale_factor=2.0), e1], 1))  # (B, c1, ..)


class LidarSegNet(nn.Module):
    """Voxel statistics -> 32 features and 22 class scores per voxel (module docstring)."""

    def __init__(self, grid: VoxelGrid | None = None, config: SegNetConfig | None = None):
        super().__init__()
        self.grid, self.config = grid or VoxelGrid(), config or SegNetConfig()
        grid, config = self.grid, self.config
        c, (c1, c2, c3) = config.features, config.bev
        self.voxel_mlp = nn.Sequential(nn.Linear(NUM_STATS + grid.z_bins, c), nn.ReLU(),
                                       nn.Linear(c, c), nn.ReLU())
        self.to_bev = nn.Linear(c, c1)
        self.bev = BEVUNet(c1, c2, c3)
        self.head = nn.Sequential(nn.Linear(c + c1, 2 * c), nn.ReLU(), nn.Linear(2 * c, c),
                                  nn.ReLU())
        self.classifier = nn.Linear(c, config.classes)
        self.point_head = nn.Sequential(nn.Linear(c + NUM_POINT_STATS, c), nn.ReLU(),
                                        nn.Linear(c, config.classes))

    def forward(self, stats: torch.Tensor, keys: torch.Tensor, sweep: torch.Tensor):
        """stats (V, S), keys (V, 3) int64 (i, j, k), sweep (V,) int64 index in the batch ->
        features (V, 32), logits (V, 22)."""
        h = self.voxel_mlp(torch.cat([stats, F.one_hot(keys[:, 2], self.grid.z_bins)
                                      .to(stats.dtype)], 1))               # (V, 32)
        cue = torch.relu(self.to_bev(h))                                   # (V, c1)
        cell = keys[:, :2] // 2                                            # 0.8 m cells
        lo = cell.min(0).values if len(cell) else cell.new_zeros(2)
        cell = cell - lo
        size = (cell.max(0).values + 4) // 4 * 4 if len(cell) else cell.new_full((2,), 4)
        h_cells, w_cells = int(size[0]), int(size[1])
        batch = int(sweep.max()) + 1 if len(sweep) else 1
        flat = (sweep * h_cells + cell[:, 0]) * w_cells + cell[:, 1]       # (V,)
        bev = cue.new_zeros(batch * h_cells * w_cells, cue.shape[1])
        bev = bev.scatter_reduce(0, flat[:, None].expand_as(cue), cue, "amax")  # max per cell
        bev = bev.view(batch, h_cells, w_cells, -1).permute(0, 3, 1, 2)   # (B, c1, H, W)
        context = self.bev(bev.contiguous())                               # (B, c1, H, W)
        context = context.permute(0, 2, 3, 1).reshape(-1, context.shape[1])[flat]  # (V, c1)
        features = self.head(torch.cat([h, context], 1))                   # (V, 32) = f_v
        return features, self.classifier(features)                         # (V, 22)

    def point_logits(self, features: torch.Tensor, point_voxel: torch.Tensor,
                     point_stats: torch.Tensor) -> torch.Tensor:
        """features (V, 32) from ``forward``, point_voxel (N,), point_stats (N, 5) -> (N, 22)."""
        return self.point_head(torch.cat([features[point_voxel], point_stats], 1))


def voxel_batch(voxels: list[Voxels]) -> dict[str, torch.Tensor]:
    """The network's inputs for sweeps, concatenated: stats (V, S), keys (V, 3), sweep index
    (V,), point_voxel (N,) (into the concatenated voxels), point_stats (N, 5); and, where the
    voxels are labelled, labels (V,) and point_labels (N,) as classes 0-21 (-1: none)."""
    first = np.cumsum([0] + [len(v) for v in voxels[:-1]])                # (B,) first voxel
    out = {"stats": np.concatenate([v.stats for v in voxels]),
           "keys": np.concatenate([v.keys for v in voxels]),
           "sweep": np.repeat(np.arange(len(voxels)), [len(v) for v in voxels]),
           "point_voxel": np.concatenate([v.point_voxel + f for v, f in zip(voxels, first,
                                                                           strict=True)]),
           "point_stats": np.concatenate([v.point_stats for v in voxels])}
    if all(v.labels is not None for v in voxels):
        out["labels"] = np.concatenate([v.labels for v in voxels]) - 1
        out["point_labels"] = np.concatenate([v.point_labels for v in voxels]) - 1
    return {k: torch.from_numpy(v) for k, v in out.items()}
