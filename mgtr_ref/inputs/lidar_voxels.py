"""Multi-granular LiDAR voxels (paper Sec. III-A.2, Eq. 2): the 57-d voxel features V, pooled.

The paper takes a voxel feature map from a frozen LiDAR segmentation network (LidarMultiNet):
``C_l = 32`` features per voxel, concatenated with the 22-class one-hot of the predicted
segmentation and the 3-D voxel centre, ``C_v = 57`` (Sec. IV-B), then average-pools it twice so
that voxels are 0.8 m and 1.6 m wide. Here V comes from our frozen, pretrained extractor
(``mgtr_ref.lidar_net``: voxelisation, network, ``extract``) on voxels of 0.4 m x 0.4 m x
0.75 m: 32 learned features, the one-hot of the **predicted** class, the centre
(``FEATURE_SLICE``, ``CLASS_SLICE``, ``CENTRE_SLICE``).

Pooling (``pool``): a pooled voxel of factor ``f`` averages the features of the non-empty base
voxels in its ``f x f`` cells of length and width (the paper's "length and width of each LiDAR
voxel 0.8 m or 1.6 m"; ``f`` = 2, 4 on 0.4 m voxels); the height bins stay, and its centre is
the mean of theirs. Its class slots are then the fractions of its children of each class.

Taught in notebook 05 (``notebooks/05_lidar_voxel_pooling.ipynb``).

Deviations from the paper: our own small extractor trained on simulated sweeps. Averaging runs
over non-empty voxels only (dense pooling would average in empty space), in the sensor-aligned
grid, whose pooled centres are then transformed by Γ (``book/deviations.md``, rows 15-16).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mgtr_ref.inputs.config import InputConfig
from mgtr_ref.inputs.frames import AgentFrame
from mgtr_ref.lidar_net.extractor import CENTRE_SLICE, extract, load_extractor
from mgtr_ref.lidar_net.voxelize import group_mean
from mgtr_ref.scenario import LidarSweep

NUM_VOXEL_FEATURES = 57   # C_v


@dataclass(frozen=True)
class LidarVoxels:
    """Pooled non-empty voxels of one sweep at every granularity (sensor frame)."""

    features: np.ndarray     # (L, 57) float32
    granularity: np.ndarray  # (L,) int64 index into InputConfig.lidar_pool_factors
    positions: np.ndarray    # (L, 3) float64 world-frame voxel centres (token positions)

    def in_frame(self, frame: AgentFrame, keep: np.ndarray) -> np.ndarray:
        """(L', 57) features of voxels ``keep`` with their centre in a target agent's frame."""
        out = self.features[keep].copy()
        out[:, CENTRE_SLICE] = frame.points(self.positions[keep])
        return out


def _group(keys: np.ndarray):
    """Integer (N, 3) voxel keys -> (unique keys (V, 3), inverse (N,), counts (V,))."""
    uniq, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    return uniq, inverse.reshape(-1), counts


def pool(keys: np.ndarray, feats: np.ndarray, factor: int):
    """Average-pool base voxels (V, 3) integer keys, (V, 57) features by ``factor`` cells in x
    and y -> pooled keys (V', 3) and features (V', 57)."""
    pooled_keys, inverse, counts = _group(np.floor_divide(keys, [factor, factor, 1]))
    return pooled_keys, group_mean(feats.astype(np.float64), inverse, counts).astype(np.float32)


def base_voxels(sweep: LidarSweep, config: InputConfig) -> tuple[np.ndarray, np.ndarray]:
    """Keys (V, 3) and 57-d features (V, 57) of a sweep's non-empty base voxels, from the
    frozen extractor (labels are not needed: the class slots are its predictions)."""
    net = load_extractor()[0]
    if net.grid.voxel_size != config.voxel_size:
        raise ValueError(f"the LiDAR extractor's voxels are {net.grid.voxel_size} m, the "
                         f"input config asks for {config.voxel_size} m")
    near = np.linalg.norm(sweep.points[:, :3], axis=1) <= config.lidar_range
    out = extract(sweep.points[near], net)
    return out.keys, out.features


def lidar_voxels(sweep: LidarSweep, config: InputConfig) -> LidarVoxels:
    """The pooled voxels of every granularity (``lidar_pool_factors``) of one sweep."""
    keys, feats = base_voxels(sweep, config)
    all_feats, grans = [], []
    for g, factor in enumerate(config.lidar_pool_factors):
        _, pooled = pool(keys, feats, factor)                              # (V_g, 57)
        all_feats.append(pooled)
        grans.append(np.full(len(pooled), g, np.int64))
    feats = (np.concatenate(all_feats) if all_feats
             else np.zeros((0, NUM_VOXEL_FEATURES), np.float32))
    centre = feats[:, CENTRE_SLICE].astype(np.float64)
    world = centre @ sweep.sensor_to_world[:3, :3].T + sweep.sensor_to_world[:3, 3]
    return LidarVoxels(features=feats, granularity=np.concatenate(grans), positions=world)


def empty_voxels() -> LidarVoxels:
    """No LiDAR (a scene without a sweep): zero tokens, so the model sees only masks."""
    return LidarVoxels(np.zeros((0, NUM_VOXEL_FEATURES), np.float32), np.zeros(0, np.int64),
                       np.zeros((0, 3)))
