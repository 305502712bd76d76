"""The frozen LiDAR feature extractor: a sweep -> the paper's 57-d voxel features V (Sec. III-A.2).

For every non-empty base voxel (0.4 m x 0.4 m x one height bin) of a sweep, the paper's
voxel feature is (Sec. IV-B)

.. math::  V_v = [\\, f_v \\in \\mathbb{R}^{32},\\ \\mathrm{onehot}(\\arg\\max \\ell_v) \\in
           \\{0, 1\\}^{22},\\ (x_v, y_v, z_v) \\,] \\in \\mathbb{R}^{57}

with ``f_v`` the segmentation network's last hidden layer, ``ell_v`` its class scores and
``(x_v, y_v, z_v)`` the voxel centre (sensor frame). The network is pretrained by
``mgtr-ref lidar-pretrain`` and shipped in ``mgtr_ref/lidar_net/weights/``; it is loaded with
``torch.load(..., weights_only=True)`` and frozen (``requires_grad`` off, eval mode, run under
``torch.no_grad``), exactly as the paper uses LidarMultiNet: motion training never changes it.

Layout of the 57 columns (``FEATURE_SLICE``, ``CLASS_SLICE``, ``CENTRE_SLICE``): 0-31
features, 32-53 one-hot of the predicted class (LidarClass 1-22 in order), 54-56 centre.

Taught in notebook 05b (``notebooks/05b_lidar_extractor.ipynb``).

Deviations from the paper: our own small network trained on simulated sweeps instead of
LidarMultiNet trained on the Waymo Open Dataset (``book/deviations.md``).
"""
from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from mgtr_ref.lidar_net.network import LidarSegNet, SegNetConfig, voxel_batch
from mgtr_ref.lidar_net.voxelize import NUM_CLASSES, VoxelGrid, Voxels, voxelize

WEIGHTS = Path(__file__).parent / "weights" / "lidar_segnet.pt"
FEATURE_SLICE, CLASS_SLICE, CENTRE_SLICE = slice(0, 32), slice(32, 54), slice(54, 57)


class CheckpointError(ValueError):
    """A LiDAR extractor checkpoint that cannot be loaded (names the file and the reason)."""


@dataclass(frozen=True)
class ExtractedVoxels:
    """The 57-d features of one sweep's non-empty base voxels. ``V`` voxels."""

    keys: np.ndarray       # (V, 3) int64 grid cell (i, j) and height bin k
    features: np.ndarray   # (V, 57) float32 [f_v, one-hot class, centre]
    classes: np.ndarray    # (V,) int64 predicted LidarClass 1-22
    voxels: Voxels         # the voxelisation (point -> voxel map, statistics)


def save_checkpoint(path, net: LidarSegNet, meta: dict) -> None:
    """Write weights, the grid, the widths and ``meta`` (JSON-able) as a weights-only file."""
    state = {"state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()},
             "grid": asdict(net.grid), "config": asdict(net.config),
             "meta_json": json.dumps(meta, sort_keys=True)}
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    tmp.replace(path)


def load_checkpoint(path) -> tuple[LidarSegNet, dict]:
    """A weights-only checkpoint -> (frozen network on the CPU, its metadata)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such LiDAR extractor checkpoint")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except Exception as exc:  # noqa: BLE001 (pickle and torch raise several kinds)
        raise CheckpointError(f"{path}: not a weights-only checkpoint (torch.load with "
                              f"weights_only=True refused it: {type(exc).__name__})") from exc
    missing = {"state_dict", "grid", "config", "meta_json"} - set(state)
    if missing:
        raise CheckpointError(f"{path}: missing fields {sorted(missing)}")
    config = SegNetConfig(**{k: tuple(v) if isinstance(v, list) else v
                             for k, v in state["config"].items()})
    net = LidarSegNet(VoxelGrid(**state["grid"]), config)
    net.load_state_dict(state["state_dict"])
    return freeze(net), json.loads(state["meta_json"])


def freeze(net: LidarSegNet) -> LidarSegNet:
    """Eval mode, no gradients: the network is a fixed feature extractor from here on."""
    net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    return net


@functools.lru_cache(maxsize=4)
def load_extractor(path: str | None = None) -> tuple[LidarSegNet, dict]:
    """The shipped extractor (or the one at ``path``), loaded once per process."""
    return load_checkpoint(path or WEIGHTS)


def weights_id(path: str | None = None) -> str:
    """First 12 hex digits of the checkpoint's SHA-256: names the features it makes."""
    return hashlib.sha256(Path(path or WEIGHTS).read_bytes()).hexdigest()[:12]


def extract(points: np.ndarray, net: LidarSegNet | None = None) -> ExtractedVoxels:
    """(N, 4) sensor-frame points -> the 57-d features V of every non-empty voxel (Eq. above)."""
    net = net if net is not None else load_extractor()[0]
    voxels = voxelize(points, net.grid)
    t = voxel_batch([voxels])
    with torch.no_grad():
        feats, logits = net(t["stats"], t["keys"], t["sweep"])             # (V, 32), (V, 22)
    classes = logits.argmax(1).numpy()                                     # (V,) 0-21
    one_hot = np.eye(NUM_CLASSES, dtype=np.float32)[classes]               # (V, 22)
    features = np.concatenate([feats.numpy(), one_hot, voxels.centres.astype(np.float32)], 1)
    return ExtractedVoxels(keys=voxels.keys, features=features, classes=classes + 1,
                           voxels=voxels)
