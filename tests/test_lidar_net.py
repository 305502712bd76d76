"""The LiDAR feature extractor: voxelisation, the 57-d layout, frozen shipped weights."""
from pathlib import Path

import numpy as np
import pytest
import torch

from mgtr_ref.inputs.lidar_voxels import pool
from mgtr_ref.io import read_scenarios
from mgtr_ref.lidar_net.extractor import (CLASS_SLICE, CENTRE_SLICE, WEIGHTS, CheckpointError,
                                          extract, load_checkpoint, load_extractor,
                                          save_checkpoint)
from mgtr_ref.lidar_net.network import LidarSegNet
from mgtr_ref.lidar_net.voxelize import VoxelGrid, voxelize

SAMPLES = Path("data_samples/town/samples.tfrecord-00000-of-00001")
AV2 = Path("../shared/data/real/av2/sensor_7fab2350")


@pytest.fixture(scope="module")
def scenes():
    return read_scenarios(SAMPLES)[:4]


def test_voxelize_a_hand_made_point_set():
    grid = VoxelGrid()  # 0.4 m cells from -75 m (cell 187 spans x in [-0.2, 0.2)), 0.75 m bins
    points = np.array([[0.05, 0.1, -1.9, 0.2],    # cell (187, 187), bin 1 (-2.25 .. -1.5)
                       [-0.05, 0.1, -1.7, 0.4],   # same voxel
                       [0.05, 0.1, -0.2, 1.0],    # same pillar, bin 3 (-0.75 .. 0)
                       [-0.3, 0.5, -1.9, 0.0],    # cell (186, 188)
                       [80.0, 0.0, 0.0, 0.0],     # outside the grid
                       [0.0, 0.0, 3.5, 0.0]], np.float32)  # above z_max
    labels = np.array([18, 19, 15, 22, 18, 15])
    v = voxelize(points, grid, labels)
    assert v.kept.tolist() == [True, True, True, True, False, False]
    assert v.keys.tolist() == [[186, 188, 1], [187, 187, 1], [187, 187, 3]]
    assert v.point_voxel.tolist() == [1, 1, 2, 0]
    np.testing.assert_allclose(v.centres[1], [0.0, 0.0, -1.875], atol=1e-9)
    two = v.stats[1]
    assert two[0] == pytest.approx(np.log(3))                    # log(1 + 2 points)
    assert two[1] == pytest.approx(0.0, abs=1e-6)                # x offsets -0.05, +0.05 m
    assert two[4] == pytest.approx(0.125, abs=1e-6)              # std 0.05 m = 0.125 voxel
    assert two[9] == pytest.approx(0.3) and two[10] == pytest.approx(0.4)  # intensity
    assert two[14] == pytest.approx(0.1, abs=1e-6)               # mean -1.8 m, ground -1.9 m
    assert v.stats[2, 14] == pytest.approx(1.7, abs=1e-6)        # the bush above that ground
    np.testing.assert_allclose(two[15:], [0, np.log(3), 0, np.log(2), 0, 0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(v.point_stats[2], [0.125, 0.25, (-0.2 + 0.375) / 0.75, 1.0,
                                                  1.7], atol=1e-6)
    assert v.labels.tolist() == [22, 18, 15]                     # tie 18/19: the lower class
    assert v.point_labels.tolist() == [18, 19, 15, 22]


def test_pooling_preserves_means(scenes):
    out = extract(scenes[0].lidar.points)
    for factor in (2, 4):
        keys, pooled = pool(out.keys, out.features, factor)
        groups = np.unique(np.floor_divide(out.keys, [factor, factor, 1]), axis=0,
                           return_counts=True)[1]
        np.testing.assert_allclose((pooled * groups[:, None]).sum(0), out.features.sum(0),
                                   rtol=1e-4, atol=1e-2)
        assert len(keys) == len(groups) < len(out.keys)
        assert np.array_equal(np.unique(keys[:, 2]), np.unique(out.keys[:, 2]))  # heights kept


def test_the_57_dim_layout(scenes):
    out = extract(scenes[1].lidar.points)
    assert out.features.shape == (len(out.keys), 57) and out.features.dtype == np.float32
    one_hot = out.features[:, CLASS_SLICE]
    assert set(np.unique(one_hot)) <= {0.0, 1.0}
    np.testing.assert_array_equal(one_hot.sum(1), 1.0)
    np.testing.assert_array_equal(one_hot.argmax(1) + 1, out.classes)
    grid = load_extractor()[0].grid
    i, j, k = out.keys.T
    expected = np.stack([-grid.range + (i + 0.5) * grid.voxel_size,
                         -grid.range + (j + 0.5) * grid.voxel_size,
                         grid.z_min + (k + 0.5) * grid.z_size], 1)
    np.testing.assert_allclose(out.features[:, CENTRE_SLICE], expected, atol=1e-4)


def test_shipped_extractor_segments_unseen_sample_towns(scenes):
    from mgtr_ref.lidar_net.pretrain import confusion, iou_table

    net, meta = load_extractor()
    scores = iou_table(confusion(net, [(s.lidar.points, s.lidar.labels) for s in scenes]))
    assert scores["mIoU"] >= 0.55, scores
    for name in ("ROAD", "SIDEWALK", "BUILDING", "VEGETATION", "CAR"):
        assert scores[name] >= 0.6, (name, scores)
    assert meta["val_iou"]["mIoU"] >= 0.55 and meta["command"].startswith("mgtr-ref")
    assert WEIGHTS.stat().st_size <= 5_000_000


def test_loading_refuses_a_checkpoint_that_is_not_weights_only(tmp_path):
    path = tmp_path / "pickled.pt"
    torch.save({"state_dict": {}, "grid": VoxelGrid(), "config": {}, "meta_json": "{}"}, path)
    with pytest.raises(CheckpointError, match="pickled.pt: not a weights-only checkpoint"):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match="no such"):
        load_checkpoint(tmp_path / "absent.pt")


def test_checkpoint_round_trip_and_frozen_network(tmp_path, scenes):
    torch.manual_seed(3)
    net = LidarSegNet()
    save_checkpoint(tmp_path / "x.pt", net, {"note": "test"})
    loaded, meta = load_checkpoint(tmp_path / "x.pt")
    assert meta == {"note": "test"} and not loaded.training
    assert not any(p.requires_grad for p in loaded.parameters())
    points = scenes[0].lidar.points
    np.testing.assert_array_equal(extract(points, net.eval()).features,
                                  extract(points, loaded).features)


def test_frozen_extractor_is_not_changed_by_motion_training(scenes):
    from mgtr_ref.inputs.sample import collate, scene_samples
    from mgtr_ref.model.mgtr import MGTR, tiny

    net = load_extractor()[0]
    before = {k: v.clone() for k, v in net.state_dict().items()}
    config = tiny()
    samples = scene_samples(scenes[0], config.inputs)
    batch = collate(samples, config.inputs)
    assert batch.lidar_token_mask.any()
    torch.manual_seed(0)
    model = MGTR(config, goals=torch.randn(3, config.decoder.num_goals, 2) * 10)
    ids = {id(p) for p in model.parameters()}
    assert not any(id(p) in ids for p in net.parameters())
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-2)
    for _ in range(2):
        loss = model.loss(batch)["total"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    for k, v in net.state_dict().items():
        assert torch.equal(v, before[k]), k


def test_pretraining_is_deterministic(tmp_path, scenes):
    from mgtr_ref.io import write_scenarios
    from mgtr_ref.lidar_net.pretrain import PretrainConfig, pretrain

    write_scenarios(tmp_path / "train.tfrecord", scenes[:2])
    write_scenarios(tmp_path / "val.tfrecord", scenes[2:3])
    config = PretrainConfig(epochs=1, batch=2, seed=5)
    metas = [pretrain([tmp_path / "train.tfrecord"], [tmp_path / "val.tfrecord"],
                      tmp_path / f"{k}.pt", config, progress=False) for k in "ab"]
    a, b = (torch.load(tmp_path / f"{k}.pt", weights_only=True)["state_dict"] for k in "ab")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert metas[0]["history"] == metas[1]["history"]
    assert (tmp_path / "a.pt.json").exists()


@pytest.mark.skipif(not AV2.exists(), reason=f"{AV2} absent (real Argoverse 2 samples)")
def test_real_argoverse_sweep_runs_through_the_extractor():
    from mgtr_ref.lidar_net.av2 import read_av2_sweep

    path = sorted((AV2 / "sensors" / "lidar").glob("*.feather"))[0]
    points = read_av2_sweep(path)
    assert points.shape[1] == 4 and len(points) > 10_000 and np.isfinite(points).all()
    assert 0.0 <= points[:, 3].min() and points[:, 3].max() <= 1.0
    ground = np.percentile(points[np.hypot(points[:, 0], points[:, 1]) < 15, 2], 10)
    assert -2.5 < ground < -1.0                     # the road lies below the roof sensor
    out = extract(points)
    assert len(out.keys) > 1000 and np.isfinite(out.features).all()


def test_lidar_tokens_carry_the_extractors_classes_and_the_cache_knows_its_weights(
        tmp_path, scenes, monkeypatch):
    from mgtr_ref.inputs import sample_cache as cache_module
    from mgtr_ref.inputs.config import paper
    from mgtr_ref.inputs.lidar_voxels import lidar_voxels
    from mgtr_ref.inputs.sample_cache import SampleCache

    tokens = lidar_voxels(scenes[0].lidar, paper())
    assert tokens.features.shape[1] == 57
    fine = tokens.features[tokens.granularity == 0, CLASS_SLICE]        # class fractions
    np.testing.assert_allclose(fine.sum(1), 1.0, rtol=1e-5)
    # The most common predicted class of the fine tokens is the most common true class of
    # the points (the road, in a street scene).
    true = np.bincount(scenes[0].lidar.labels, minlength=23)[1:].argmax()
    assert np.bincount(fine.argmax(1), minlength=22).argmax() == true
    before = SampleCache(tmp_path, paper()).directory
    monkeypatch.setattr(cache_module, "weights_id", lambda: "other-weights")
    assert SampleCache(tmp_path, paper()).directory != before           # new weights, new cache


def test_lidar_pretrain_command_refuses_validating_on_training_files(tmp_path, capsys):
    from mgtr_ref.cli import main

    assert main(["lidar-pretrain", "--train", str(SAMPLES), "--val", str(SAMPLES),
                 "--out", str(tmp_path / "x.pt")]) == 2
    assert "share 1 file(s)" in capsys.readouterr().err
    assert main(["lidar-pretrain", "--train", str(tmp_path), "--val", str(SAMPLES),
                 "--out", str(tmp_path / "x.pt")]) == 2
    assert "no TFRecord files" in capsys.readouterr().err
    assert not (tmp_path / "x.pt").exists()

