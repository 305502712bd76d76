"""The context-use measurements (``mgtr_ref.diagnostics``): removed tokens take part in
nothing, a model without LiDAR is untouched by removing LiDAR, and the layer, loss and
metrics figures say what they claim."""
from dataclasses import replace

import numpy as np
import pytest
import torch

from mgtr_ref.diagnostics import (context_use, layer_refinement, loss_shares,
                                  prediction_change, without)
from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.io import read_scenarios
from mgtr_ref.model.mgtr import MGTR, ablation, tiny

TOWN = "data_samples/town/samples.tfrecord-00000-of-00001"


def _model(row: str = "motion_aware_search") -> MGTR:
    cfg = ablation(tiny(), row)
    torch.manual_seed(0)
    goals = torch.randn(3, cfg.decoder.num_goals, 2) * 20
    return MGTR(cfg, goals).eval()


@pytest.fixture(scope="module")
def scenes():
    return read_scenarios(TOWN)[:3]


@pytest.fixture(scope="module")
def batch(scenes):
    cfg = tiny()
    samples = [s for scene in scenes for s in scene_samples(scene, cfg.inputs)][:8]
    return collate(samples, cfg.inputs)


@pytest.mark.parametrize("kind, fields", [
    ("map", ("map_points", "map_positions")),
    ("lidar", ("lidar_features", "lidar_positions")),
])
def test_removed_tokens_take_part_in_nothing(batch, kind, fields):
    """Once a kind is removed, what its tokens hold changes no output."""
    model = _model()
    cut = without(batch, kind)
    noise = replace(cut, **{f: getattr(cut, f) + 7.0 * torch.randn_like(getattr(cut, f))
                            for f in fields})
    with torch.no_grad():
        (_, a), (_, b) = model(cut), model(noise)
    torch.testing.assert_close(a.trajectories[-1], b.trajectories[-1], rtol=0, atol=1e-5)
    torch.testing.assert_close(a.logits[-1], b.logits[-1], rtol=0, atol=1e-5)


def test_removing_agents_keeps_the_target_only(batch):
    cut = without(batch, "agents")
    assert cut.agent_token_mask[:, 0].equal(batch.agent_token_mask[:, 0])
    assert not cut.agent_token_mask[:, 1:].any() and not cut.agent_mask[:, 1:].any()
    assert batch.agent_token_mask[:, 1:].any()            # there were others to remove
    with pytest.raises(ValueError, match="kind must be one of"):
        without(batch, "roads")


def test_lidar_changes_a_lidar_model_and_nothing_else(batch):
    """The control: removing LiDAR moves the predictions of a row that reads LiDAR and not
    by a bit those of the row before it, which has no LiDAR tokens."""
    with_lidar = prediction_change(_model("multi_granular_lidar"), batch, "lidar")
    without_lidar = prediction_change(_model("multi_granular_map"), batch, "lidar")
    assert (with_lidar["endpoint_m"] > 0).all() and (with_lidar["probability_tv"] > 0).all()
    assert (without_lidar["endpoint_m"] == 0).all()
    assert (without_lidar["probability_tv"] == 0).all()


def test_layer_refinement_starts_from_the_goals(batch):
    layers = layer_refinement(_model(), batch)
    assert len(layers) == tiny().decoder.num_layers
    first = layers[0]
    assert first["from_query_m"] == pytest.approx(first["from_goal_m"])   # layer 1 starts there
    assert first["goal_error_m"] == layers[-1]["goal_error_m"] > 0


def test_loss_shares_are_the_weighted_terms(batch):
    model = _model()
    shares = loss_shares(model, batch)
    with torch.no_grad():
        parts = model.loss(batch)
    assert sum(s["share"] for s in shares.values()) == pytest.approx(1.0)
    total = sum(s["weighted"] for s in shares.values())
    assert total == pytest.approx(float(parts["total"]), rel=1e-5)


def test_context_use_reports_every_kind_group_and_metric(scenes):
    report = context_use(_model(), scenes, batch_size=4)
    targets = sum(len(s.tracks_to_predict) for s in scenes)
    assert report["samples"] == report["groups"]["all"] == targets
    assert sum(report["groups"][t] for t in ("vehicle", "pedestrian", "cyclist")) <= targets
    assert set(report["masking"]) == {"agents", "map", "lidar"}
    assert report["masking"]["map"]["all"]["endpoint_m"] > 0
    assert set(report["metrics"]) == {"full", "without agents", "without map",
                                      "without lidar"}
    assert report["metrics"]["full"] != report["metrics"]["without map"]
    assert np.isfinite(report["metrics"]["full"]["minFDE"]["average"])


def test_token_reach_follows_the_knn_neighbourhoods(batch):
    """One encoder layer: LiDAR reaches the target exactly when one of its k neighbours is a
    LiDAR token; more layers reach at least as far; a row without LiDAR has none."""
    from mgtr_ref.diagnostics import token_reach
    from mgtr_ref.model.local_attention import knn

    model = _model("multi_granular_lidar")
    one = MGTR(replace(model.config, encoder=replace(model.config.encoder, num_layers=1)),
               model.decoder.goals).eval()
    reach_one, reach = token_reach(one, batch), token_reach(model, batch)
    with torch.no_grad():
        _, positions, mask = model.encoder.tokens(batch)
    index, valid = knn(positions, mask, model.config.encoder.num_neighbors)
    first_lidar = batch.agent_features.shape[1] + batch.map_points.shape[1]
    direct = ((index[:, 0] >= first_lidar) & valid[:, 0]).any(-1).numpy()
    assert (reach_one["lidar_to_target"] == direct).all()
    assert (reach["lidar_to_target"] >= reach_one["lidar_to_target"]).all()
    assert (reach["map_reach_m"] > 0).all() and (reach["nearest_map_m"] >= 0).all()
    assert ((reach["lidar_along_path"] >= 0) & (reach["lidar_along_path"] <= 1)).all()
    none = token_reach(_model("multi_granular_map"), batch)
    assert not none["lidar_to_target"].any() and np.isnan(none["lidar_reach_m"]).all()
