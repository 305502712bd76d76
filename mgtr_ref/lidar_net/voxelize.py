"""Voxelisation of a LiDAR sweep for the segmentation network (paper Sec. III-A.2, IV-B).

The paper's extractor (LidarMultiNet) works on a voxel grid around the self-driving car. Ours
is a grid of ``voxel_size`` = 0.4 m in x and y (so that average pooling twice gives the paper's
0.8 m and 1.6 m granularities) and ``z_bins`` height bins between ``z_min`` and ``z_max``, in
the sensor frame (x forward, z up). Each non-empty voxel ``v`` gets ``S = 23`` statistics of
its points and of its pillar, the network's input:

    ====== ========================================================================
    0      log(1 + number of points)
    1-3    mean offset of the points from the voxel centre (x, y, z), in voxel units
    4-6    standard deviation of those offsets (x, y, z), in voxel units
    7-8    lowest and highest point's z offset, in voxel units
    9-11   intensity mean, maximum and standard deviation
    12     distance of the voxel centre from the sensor / range
    13     height of the voxel centre in the sensor frame / 3 m
    14     mean point height above the lowest point of its pillar (m): the local ground
    15-22  the pillar's profile: log(1 + points) in each of its 8 height bins
    ====== ========================================================================

Each kept point also gets 5 numbers for the network's point head (``point_stats``): its
offset from the voxel centre (x, y, z, voxel units), its intensity and its height above the
pillar's lowest point (m).

A *pillar* is the column of voxels over one (x, y) cell. The grid is ``W x W`` pillars with
``W = 2 * range / voxel_size`` (375 at 75 m); pillar ``(i, j)`` covers
``x in [-range + i * 0.4, -range + (i + 1) * 0.4)`` and likewise ``y`` with ``j``.

Labels (training): a voxel's label is the majority ``LidarClass`` of its points (UNDEFINED
points do not vote); segmentation is scored per point, each point taking its voxel's class.

Taught in notebook 05b (``notebooks/05b_lidar_extractor.ipynb``).

Deviations from the paper: our own small grid and statistics; LidarMultiNet's are not public
in a form we can use (``book/deviations.md``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NUM_STATS = 23   # S
NUM_POINT_STATS = 5
NUM_CLASSES = 22  # Waymo's segmentation classes, LidarClass 1-22


@dataclass(frozen=True)
class VoxelGrid:
    """The voxel grid around the sensor (sensor frame)."""

    voxel_size: float = 0.4   # m in x and y, the paper's base voxel (Sec. IV-B)
    z_min: float = -3.0       # m, below the road under a roof-mounted sensor
    z_max: float = 3.0        # m above the sensor
    z_bins: int = 8           # height bins of 0.75 m (ours)
    range: float = 75.0       # m, half the grid's width (the top LiDAR's range)

    @property
    def width(self) -> int:
        """W: pillars per side."""
        return int(round(2 * self.range / self.voxel_size))

    @property
    def z_size(self) -> float:
        return (self.z_max - self.z_min) / self.z_bins


@dataclass(frozen=True)
class Voxels:
    """The non-empty voxels of one sweep. ``V`` voxels, ``N`` points kept."""

    keys: np.ndarray         # (V, 3) int64 (i, j, k): x cell, y cell, height bin
    stats: np.ndarray        # (V, S) float32 point statistics (module docstring)
    centres: np.ndarray      # (V, 3) float64 voxel centres in the sensor frame, m
    point_voxel: np.ndarray  # (N,) int64 voxel of each kept point
    point_stats: np.ndarray  # (N, 5) float32 offset, intensity, height above the pillar's ground
    kept: np.ndarray         # (N0,) bool: which input points lie inside the grid
    labels: np.ndarray | None = None  # (V,) int64 majority class 1-22 (0: none), if labelled
    point_labels: np.ndarray | None = None  # (N,) int64 class of each kept point, if labelled

    def __len__(self) -> int:
        return len(self.keys)


def group_mean(values: np.ndarray, inverse: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Per-group mean of (N, C) values -> (G, C); ``inverse`` (N,) group of each row,
    ``count`` (G,) rows per group (the averaging of the paper's pooling P, Eq. 2)."""
    out = np.zeros((len(count), values.shape[1]))
    np.add.at(out, inverse, values)
    return out / count[:, None]


def voxelize(points: np.ndarray, grid: VoxelGrid, labels: np.ndarray | None = None) -> Voxels:
    """(N0, 4) sensor-frame x, y, z, intensity (+ optional (N0,) labels) -> ``Voxels``: the
    voxel space D x H x W of the paper's extractor (Sec. III-A.2), ours in the docstring."""
    points = np.asarray(points, np.float64)
    if points.ndim != 2 or points.shape[1] != 4:
        raise ValueError(f"points must be (N, 4) x, y, z, intensity, got {points.shape}")
    size, w = grid.voxel_size, grid.width
    ij = np.floor((points[:, :2] + grid.range) / size).astype(np.int64)        # (N0, 2)
    k = np.floor((points[:, 2] - grid.z_min) / grid.z_size).astype(np.int64)   # (N0,)
    kept = ((ij >= 0) & (ij < w)).all(1) & (k >= 0) & (k < grid.z_bins) & \
        np.isfinite(points).all(1)
    pts, ij, k = points[kept], ij[kept], k[kept]
    flat = (ij[:, 0] * w + ij[:, 1]) * grid.z_bins + k                          # (N,)
    uniq, inverse, count = np.unique(flat, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    keys = np.stack([uniq // grid.z_bins // w, uniq // grid.z_bins % w, uniq % grid.z_bins],
                    1)                                                          # (V, 3)
    scale = np.array([size, size, grid.z_size])
    centres = np.stack([-grid.range + (keys[:, 0] + 0.5) * size,
                        -grid.range + (keys[:, 1] + 0.5) * size,
                        grid.z_min + (keys[:, 2] + 0.5) * grid.z_size], 1)     # (V, 3)
    offset = (pts[:, :3] - centres[inverse]) / scale                            # (N, 3)
    mean = group_mean(offset, inverse, count)
    std = np.sqrt(np.maximum(group_mean(offset ** 2, inverse, count) - mean ** 2, 0))
    zlo, zhi = np.full(len(uniq), np.inf), np.full(len(uniq), -np.inf)
    np.minimum.at(zlo, inverse, offset[:, 2])
    np.maximum.at(zhi, inverse, offset[:, 2])
    inten = pts[:, 3]
    imean = group_mean(inten[:, None], inverse, count)[:, 0]
    istd = np.sqrt(np.maximum(group_mean(inten[:, None] ** 2, inverse, count)[:, 0]
                              - imean ** 2, 0))
    imax = np.full(len(uniq), -np.inf)
    np.maximum.at(imax, inverse, inten)
    pillar = uniq // grid.z_bins                                                # (V,)
    _, pillar_of = np.unique(pillar, return_inverse=True)
    ground = np.full(pillar_of.max() + 1 if len(pillar_of) else 0, np.inf)
    np.minimum.at(ground, pillar_of[inverse], pts[:, 2])                        # lowest point
    zmean = centres[:, 2] + mean[:, 2] * grid.z_size
    column = np.zeros((len(ground), grid.z_bins))
    column[pillar_of, keys[:, 2]] = np.log1p(count)                             # (P, 8)
    stats = np.concatenate([
        np.log1p(count)[:, None], mean, std, zlo[:, None], zhi[:, None], imean[:, None],
        imax[:, None], istd[:, None],
        np.linalg.norm(centres, axis=1, keepdims=True) / grid.range,
        centres[:, 2:3] / 3.0, (zmean - ground[pillar_of])[:, None],
        column[pillar_of]], 1)                                                  # (V, S)
    point_stats = np.concatenate([offset, inten[:, None],
                                  (pts[:, 2] - ground[pillar_of[inverse]])[:, None]], 1)
    voxel_labels = point_labels = None
    if labels is not None:
        point_labels = np.asarray(labels)[kept].astype(np.int64)
        voxel_labels = majority_labels(point_labels, inverse, len(uniq))
    return Voxels(keys=keys, stats=stats.astype(np.float32), centres=centres,
                  point_voxel=inverse, point_stats=point_stats.astype(np.float32), kept=kept,
                  labels=voxel_labels, point_labels=point_labels)


def majority_labels(labels: np.ndarray, inverse: np.ndarray, voxels: int) -> np.ndarray:
    """(N,) point classes -> (V,) the most frequent class 1-22 of each voxel (0 if none; ties
    go to the lower class): a voxel's label, the one-hot of Sec. IV-B for true labels."""
    votes = np.zeros((voxels, NUM_CLASSES + 1), np.int64)
    np.add.at(votes, (inverse, labels.astype(np.int64)), 1)
    votes[:, 0] = 0                                              # UNDEFINED does not vote
    return np.where(votes.max(1) > 0, votes.argmax(1), 0)
