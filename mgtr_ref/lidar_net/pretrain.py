"""``mgtr-ref lidar-pretrain``: train the LiDAR segmentation network on simulated sweeps.

The paper's extractor is pretrained for LiDAR segmentation before motion training and frozen
(Sec. IV-B). Ours learns from the sample town's sweeps, whose every point carries its true
``LidarClass``. Training minimises the class-weighted cross-entropy over voxels (each voxel
labelled by its points' majority class),

.. math::  \\mathcal{L} = -\\frac{\\sum_v w_{y_v} \\log \\mathrm{softmax}(\\ell_v)_{y_v}}
           {\\sum_v w_{y_v}}, \\qquad w_c = (n_c / n)^{-1/2} \\text{ (normalised)},

with AdamW, a cosine learning rate, random yaw rotations and mirror images of every sweep,
random 51.2 m square windows of it (a quarter of the work of a whole sweep), and a fixed seed
(same data and seed: same weights on the CPU). The point head's cross-entropy over points,
with the same weights, is added. After each epoch the network is scored per point (point
head) on sweeps of towns never seen in training: per-class IoU ``TP / (TP + FP + FN)`` and
their mean (mIoU) over the classes that occur. The best epoch's weights are written, with
the command, data and scores (also per voxel: the class each voxel's 57-d feature carries),
as a weights-only checkpoint.

Taught in notebook 05b (``notebooks/05b_lidar_extractor.ipynb``).

Deviations from the paper: simulated training data instead of Waymo's labelled sweeps.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from mgtr_ref.lidar_net.extractor import save_checkpoint
from mgtr_ref.lidar_net.network import LidarSegNet, voxel_batch
from mgtr_ref.lidar_net.voxelize import NUM_CLASSES, VoxelGrid, Voxels, voxelize
from mgtr_ref.runtime import deterministic
from mgtr_ref.scenario import LidarClass


@dataclass(frozen=True)
class PretrainConfig:
    """How the segmentation network is trained."""

    epochs: int = 12
    batch: int = 4                 # sweeps per step
    lr: float = 3e-3               # AdamW, cosine to 0
    weight_decay: float = 1e-4
    augment: bool = True           # random yaw and mirror of every sweep, every epoch
    crop: float = 51.2             # m, side of the square window trained on (0: whole sweeps)
    crop_reach: float = 25.0       # m, how far from the sensor a window's centre may lie
    seed: int = 0


def read_sweeps(paths) -> list[tuple[np.ndarray, np.ndarray]]:
    """(points (N, 4), labels (N,)) of every scenario with a sweep in the TFRecord files."""
    from mgtr_ref.io import iter_scenarios

    sweeps = []
    for path in paths:
        for scenario in iter_scenarios(path):
            if scenario.lidar is not None:
                sweeps.append((scenario.lidar.points, scenario.lidar.labels))
    if not sweeps:
        raise ValueError(f"no LiDAR sweeps in {[str(p) for p in paths]}")
    return sweeps


def tfrecords(directory) -> list[Path]:
    """The TFRecord files of a ``mgtr-ref simulate`` output directory, a file or a glob
    pattern (``mgtr_ref.io.scenario_files``: the files a manifest lists, never hidden or
    ``*.part`` files)."""
    from mgtr_ref.io import scenario_files

    return scenario_files([directory], flag="input")


def augment(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A random yaw rotation about the sensor, and a mirror image (y -> -y) half the time
    (training augmentation, ours: the paper does not describe LidarMultiNet's training)."""
    angle = rng.uniform(-np.pi, np.pi)
    c, s = np.cos(angle), np.sin(angle)
    out = points.astype(np.float64).copy()
    out[:, :2] = points[:, :2] @ np.array([[c, s], [-s, c]])
    if rng.random() < 0.5:
        out[:, 1] = -out[:, 1]
    return out


def crop(points: np.ndarray, labels: np.ndarray, config: PretrainConfig, rng):
    """The points of a random square window near the sensor (training is cheaper on windows;
    the network is convolutional, so it runs on whole sweeps all the same)."""
    if config.crop <= 0:
        return points, labels
    centre = rng.uniform(-config.crop_reach, config.crop_reach, 2)
    inside = (np.abs(points[:, :2] - centre) < config.crop / 2).all(1)
    return points[inside], labels[inside]


def class_weights(voxels: list[Voxels]) -> torch.Tensor:
    """(22,) w_c proportional to (n_c / n)^(-1/2), mean 1 over the classes that occur; 0 else
    (the loss in the module docstring)."""
    counts = np.bincount(np.concatenate([v.labels for v in voxels]), minlength=NUM_CLASSES + 1)
    counts = counts[1:].astype(np.float64)
    w = np.where(counts > 0, (counts / counts.sum()).clip(1e-12) ** -0.5, 0.0)
    return torch.tensor(w / w[counts > 0].mean(), dtype=torch.float32)


def predict(net: LidarSegNet, voxels: Voxels) -> tuple[np.ndarray, np.ndarray]:
    """Classes 1-22 of one sweep's voxels (V,) (voxel head) and points (N,) (point head)."""
    t = voxel_batch([voxels])
    with torch.no_grad():
        features, logits = net(t["stats"], t["keys"], t["sweep"])        # (V, 32), (V, 22)
        points = net.point_logits(features, t["point_voxel"], t["point_stats"])  # (N, 22)
    return logits.argmax(1).numpy() + 1, points.argmax(1).numpy() + 1


def confusions(net: LidarSegNet, voxels: list[Voxels]) -> tuple[np.ndarray, np.ndarray]:
    """(23, 23) point counts [true class, predicted class] over labelled voxelised sweeps, by
    the point head and by voxel (each point takes its voxel's class: what V carries)."""
    by_point = np.zeros((NUM_CLASSES + 1, NUM_CLASSES + 1), np.int64)
    by_voxel = np.zeros_like(by_point)
    net.eval()
    for v in voxels:
        voxel_class, point_class = predict(net, v)
        np.add.at(by_point, (v.point_labels, point_class), 1)
        np.add.at(by_voxel, (v.point_labels, voxel_class[v.point_voxel]), 1)
    return by_point, by_voxel


def confusion(net: LidarSegNet, sweeps, level: str = "point") -> np.ndarray:
    """``confusions`` of labelled sweeps (points, labels) at one ``level``: "point" or "voxel"."""
    voxels = [voxelize(points, net.grid, labels) for points, labels in sweeps]
    return confusions(net, voxels)[0 if level == "point" else 1]


def iou_table(conf: np.ndarray) -> dict[str, float]:
    """Per-class IoU TP / (TP + FP + FN) for the classes present in the truth, and 'mIoU'
    (the usual segmentation score; the paper reports none for its extractor)."""
    out = {}
    for c in range(1, NUM_CLASSES + 1):
        tp, truth, pred = conf[c, c], conf[c].sum(), conf[:, c].sum() - conf[0, c]
        if truth > 0:
            out[LidarClass(c).name] = float(tp / (truth + pred - tp))
    out["mIoU"] = float(np.mean(list(out.values()))) if out else float("nan")
    return out


def _epoch(net, optimizer, schedule, train, weights, config, rng, bar) -> float:
    net.train()
    order, total = rng.permutation(len(train)), 0.0
    for start in range(0, len(order), config.batch):
        chosen = [train[i] for i in order[start:start + config.batch]]
        windows = [crop(augment(p, rng) if config.augment else p, lab, config, rng)
                   for p, lab in chosen]
        voxels = [voxelize(p, net.grid, lab) for p, lab in windows]
        t = voxel_batch(voxels)
        features, logits = net(t["stats"], t["keys"], t["sweep"])            # (V, 32), (V, 22)
        points = net.point_logits(features, t["point_voxel"], t["point_stats"])  # (N, 22)
        keep, keep_points = t["labels"] >= 0, t["point_labels"] >= 0
        loss = (F.cross_entropy(logits[keep], t["labels"][keep], weight=weights)
                + F.cross_entropy(points[keep_points], t["point_labels"][keep_points],
                                  weight=weights))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()
        total += loss.item() * len(chosen)
        bar.update(len(chosen))
    return total / len(train)


def pretrain(train_paths, val_paths, out, config: PretrainConfig | None = None,
             grid: VoxelGrid | None = None, progress: bool = True, command: str = "") -> dict:
    """Train, score on ``val_paths`` after every epoch, write the best weights to ``out``.

    Runs in ``mgtr_ref.runtime.deterministic()``, as ``train`` does: PyTorch's CPU kernels that
    accumulate gradients through indices (the voxel gathers) otherwise add in a
    thread-dependent order, and two runs with one seed would drift apart by about 1e-7 per
    step."""
    config, grid = config or PretrainConfig(), grid or VoxelGrid()
    with deterministic():                    # CPU scatter/gather sums in a fixed order
        return _pretrain(train_paths, val_paths, out, config, grid, progress, command)


def _pretrain(train_paths, val_paths, out, config: PretrainConfig, grid: VoxelGrid,
              progress: bool, command: str) -> dict:
    from tqdm import tqdm

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    train = read_sweeps(train_paths)
    val = [voxelize(p, grid, lab) for p, lab in read_sweeps(val_paths)]    # once: no augmenting
    net = LidarSegNet(grid)
    weights = class_weights([voxelize(p, grid, lab) for p, lab in train])
    optimizer = torch.optim.AdamW(net.parameters(), lr=config.lr,
                                  weight_decay=config.weight_decay)
    steps = config.epochs * -(-len(train) // config.batch)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, max(steps, 1))
    best, history, start = None, [], time.perf_counter()
    bar = tqdm(total=config.epochs * len(train), desc="lidar-pretrain", unit="sweep",
               disable=not progress)
    for epoch in range(config.epochs):
        loss = _epoch(net, optimizer, schedule, train, weights, config, rng, bar)
        scores, voxel_scores = (iou_table(c) for c in confusions(net, val))
        history.append({"epoch": epoch + 1, "loss": round(loss, 4),
                        "val_mIoU": round(scores["mIoU"], 4)})
        bar.set_postfix(loss=f"{loss:.3f}", mIoU=f"{scores['mIoU']:.3f}")
        if best is None or scores["mIoU"] > best[0]["mIoU"]:                # per point
            best = (scores, {k: v.clone() for k, v in net.state_dict().items()}, epoch + 1,
                    voxel_scores)
    bar.close()
    net.load_state_dict(best[1])
    meta = {"command": command, "config": asdict(config), "grid": asdict(grid),
            "train": [str(p) for p in train_paths], "val": [str(p) for p in val_paths],
            "train_sweeps": len(train), "val_sweeps": len(val), "best_epoch": best[2],
            "val_iou": {k: round(v, 4) for k, v in best[0].items()},
            "val_iou_voxel": {k: round(v, 4) for k, v in best[3].items()},
            "history": history,
            "seconds": round(time.perf_counter() - start, 1),
            "torch": torch.__version__}
    save_checkpoint(out, net, meta)
    Path(str(out) + ".json").write_text(json.dumps(meta, indent=1) + "\n")
    return meta
