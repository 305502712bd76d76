"""Multi-granular LiDAR voxels (paper Sec. III-A.2, Eq. 2): the 57-d voxel features V, pooled.

The paper takes a voxel feature map from a frozen LiDAR segmentation network (LidarMultiNet):
``C_l = 32`` features per voxel, concatenated with the 22-class one-hot of the predicted
segmentation and the 3-D voxel centre, ``C_v = 57`` (Sec. IV-B), then average-pools it twice so
that voxels are 0.8 m and 1.6 m wide. Two sources of V keep that 57-d contract (config
``lidar_features``):

* ``"learned"`` (the default): our frozen, pretrained extractor (``mgtr_ref.lidar_net``) on
  0.4 m x 0.4 m x 0.75 m voxels: 32 learned features, the one-hot of the **predicted** class,
  the centre. Pooling runs over length and width only (the paper's "length and width of each
  LiDAR voxel 0.8 m or 1.6 m"); the height bins stay.
* ``"interim"``: hand-made statistics of 0.4 m cubes and the one-hot of the simulator's
  **true** label (kept for comparison and for sweeps without an extractor), pooled in 3-D:

    ====== ===========================================================================
    0      log(1 + number of points)
    1-3    mean point offset from the voxel centre (x, y, z), in voxel units
    4-6    standard deviation of x, y, z (voxel units)
    7-8    lowest and highest point above the voxel centre (voxel units)
    9-12   intensity mean, standard deviation, min, max
    13     distance of the voxel from the sensor / LiDAR range
    14-19  second moments xx, yy, zz, xy, xz, yz of the offsets (voxel units²)
    20-22  linearity, planarity, scattering (covariance eigenvalue shape features)
    23     |z component| of the smallest-eigenvalue direction (1 = horizontal surface)
    24-31  8-bin histogram of point heights within the voxel (fractions)
    32-53  one-hot of the voxel's majority class (the simulator's TRUE labels, classes 1-22)
    54-56  voxel centre x, y, z (sensor frame here; the target agent's frame in tokens)
    ====== ===========================================================================

Pooling (``pool``): a pooled voxel of factor ``f`` averages the features of its non-empty
base voxels (0.4 m, so ``f`` = 2, 4 give 0.8 and 1.6 m); its centre is the mean of theirs.

Deviations from the paper: our own small extractor trained on simulated sweeps (``learned``);
the ``interim`` features are hand-made and use true labels. Averaging runs over non-empty voxels
only (dense pooling would average in empty space), and in the sensor-aligned grid, whose
pooled centres are then transformed by Γ.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mgtr_ref.inputs.config import InputConfig
from mgtr_ref.inputs.frames import AgentFrame
from mgtr_ref.lidar_net.extractor import CENTRE_SLICE, extract, load_extractor
from mgtr_ref.lidar_net.voxelize import NUM_CLASSES, group_mean, majority_labels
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


def _shape_features(offsets, inverse, counts):
    """Second moments (V, 6), eigen shape features (V, 3), surface verticality (V, 1)."""
    pairs = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]
    mom = group_mean(np.stack([offsets[:, i] * offsets[:, j] for i, j in pairs], 1), inverse,
                   counts)                                                       # (V, 6)
    cov = mom[:, [0, 3, 4, 3, 1, 5, 4, 5, 2]].reshape(-1, 3, 3)
    mean = group_mean(offsets, inverse, counts)
    cov = cov - mean[:, :, None] * mean[:, None, :]
    evals, evecs = np.linalg.eigh(cov)                                           # ascending
    l3, l2, l1 = np.maximum(evals, 0).T
    s = np.maximum(l1, 1e-9)
    shape = np.stack([(l1 - l2) / s, (l2 - l3) / s, l3 / s], 1)
    return mom, shape, np.abs(evecs[:, 2, 0])[:, None]


def voxel_features(points: np.ndarray, labels: np.ndarray, config: InputConfig):
    """(N, 4) sensor-frame points + (N,) labels -> base voxel keys (V, 3) and features (V, 57)."""
    size = config.voxel_size
    near = np.linalg.norm(points[:, :3], axis=1) <= config.lidar_range
    points, labels = points[near].astype(np.float64), labels[near]
    keys, inverse, counts = _group(np.floor(points[:, :3] / size).astype(np.int64))
    centre = (keys + 0.5) * size                                                 # (V, 3)
    off = (points[:, :3] - centre[inverse]) / size                  # (N, 3) in [-0.5, 0.5]
    inten = points[:, 3:4]
    mean_off = group_mean(off, inverse, counts)
    std = np.sqrt(np.maximum(group_mean(off ** 2, inverse, counts) - mean_off ** 2, 0))
    zmin, zmax = np.full(len(keys), np.inf), np.full(len(keys), -np.inf)
    np.minimum.at(zmin, inverse, off[:, 2])
    np.maximum.at(zmax, inverse, off[:, 2])
    imin, imax = np.full(len(keys), np.inf), np.full(len(keys), -np.inf)
    np.minimum.at(imin, inverse, inten[:, 0])
    np.maximum.at(imax, inverse, inten[:, 0])
    imean = group_mean(inten, inverse, counts)[:, 0]
    istd = np.sqrt(np.maximum(group_mean(inten ** 2, inverse, counts)[:, 0] - imean ** 2, 0))
    mom, shape, vertical = _shape_features(off, inverse, counts)
    hist_bin = np.clip(((off[:, 2] + 0.5) * 8).astype(int), 0, 7)
    hist = group_mean(np.eye(8)[hist_bin], inverse, counts)                         # (V, 8)
    majority = majority_labels(labels, inverse, len(keys))                       # (V,) 0-22
    one_hot = np.eye(NUM_CLASSES + 1)[majority][:, 1:]                           # (V, 22)
    dist = np.linalg.norm(centre, axis=1, keepdims=True) / config.lidar_range
    feats = np.concatenate([np.log1p(counts)[:, None], mean_off, std, zmin[:, None],
                            zmax[:, None], imean[:, None], istd[:, None], imin[:, None],
                            imax[:, None], dist, mom, shape, vertical, hist, one_hot, centre], 1)
    return keys, feats.astype(np.float32)


def pool(keys: np.ndarray, feats: np.ndarray, factor: int, height: bool = True):
    """Average-pool base voxels by ``factor`` per edge (``height=False``: in x and y only)
    -> pooled keys and (V', 57) features."""
    divisor = np.array([factor, factor, factor if height else 1])
    pooled_keys, inverse, counts = _group(np.floor_divide(keys, divisor))
    return pooled_keys, group_mean(feats.astype(np.float64), inverse, counts).astype(np.float32)


def base_voxels(sweep: LidarSweep, config: InputConfig) -> tuple[np.ndarray, np.ndarray]:
    """Keys (V, 3) and 57-d features (V, 57) of a sweep's non-empty base voxels (docstring)."""
    if config.lidar_features == "interim":
        return voxel_features(sweep.points, sweep.labels, config)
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
        _, pooled = pool(keys, feats, factor, height=config.lidar_features == "interim")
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
