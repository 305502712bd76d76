"""The remaining-error probe (``mgtr_ref.residual_probe``): it finds information that explains
the remaining error and finds none in noise, and its rows are the learning mode's error and
the tokens nearest its endpoint."""
import numpy as np
import pytest
import torch

from mgtr_ref.inputs.agent_polylines import FUTURE_POSITION
from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.io import read_scenarios
from mgtr_ref.model.decoder import MEAN
from mgtr_ref.model.losses import assign_modes
from mgtr_ref.model.mgtr import MGTR, ablation, tiny
from mgtr_ref.residual_probe import NEAREST, held_out_r2, probe_rows, residual_probe

TOWN = "data_samples/town/samples.tfrecord-00000-of-00001"


def _model(row: str) -> MGTR:
    cfg = ablation(tiny(), row)
    torch.manual_seed(0)
    return MGTR(cfg, torch.randn(3, cfg.decoder.num_goals, 2) * 20).eval()


@pytest.fixture(scope="module")
def scenes():
    return read_scenarios(TOWN)[:4]


def test_the_probe_finds_an_explainable_error_and_nothing_in_noise():
    rng = np.random.default_rng(0)
    x = rng.uniform(-3, 3, (1200, 6))
    explained = np.c_[2 * np.sin(x[:, 0]), x[:, 1] ** 2 - 3] + 0.3 * rng.normal(size=(1200, 2))
    found = held_out_r2(x[:800], explained[:800], x[800:], explained[800:])
    assert found["r2"] > 0.8
    assert found["probed_error_m"] < 0.5 * found["error_m"]
    noise = rng.normal(size=(1200, 2))
    none = held_out_r2(x[:800], noise[:800], x[800:], noise[800:])
    assert none["r2"] < 0.05
    assert none["probed_error_m"] >= 0.95 * none["error_m"]


def test_rows_hold_the_learning_modes_remaining_error(scenes):
    model = _model("motion_aware_search")
    rows = probe_rows(model, scenes)
    samples = [s for scene in scenes for s in scene_samples(scene, model.config.inputs)]
    batch = collate(samples, model.config.inputs)
    with torch.no_grad():
        _, dec = model(batch)
    future, mask = batch.agent_future[:, 0], batch.agent_future_mask[:, 0]
    mode = assign_modes("nearest_goal", model.decoder.goals_for(batch.agent_types[:, 0]),
                        None, future, mask)
    end = dec.trajectories[-1][torch.arange(len(mode)), mode, -1, MEAN]
    keep = mask[:, -1]
    expected = (future[:, -1, FUTURE_POSITION] - end)[keep].numpy()
    np.testing.assert_allclose(rows["remaining"], expected, atol=1e-4)
    assert len(rows["type"]) == len(expected) == len(rows["history"])
    for kind in ("lidar", "map"):
        tokens = rows[kind].reshape(len(expected), NEAREST, 4)
        assert np.any(tokens != 0)
        distance = tokens[..., 2]                       # nearest first, where found
        found = distance > 0
        assert np.all(np.diff(distance, axis=1)[found[:, 1:]] >= 0)
        offset = np.linalg.norm(tokens[..., :2], axis=-1)
        np.testing.assert_allclose(offset[found], distance[found], rtol=1e-4)


def test_a_row_without_lidar_has_an_empty_lidar_block(scenes):
    rows = probe_rows(_model("multi_granular_map"), scenes)
    assert rows["lidar"].shape[1] == NEAREST * 4
    assert not rows["lidar"].any()


def test_the_report_covers_each_type_and_block(scenes):
    rows = probe_rows(_model("motion_aware_search"), scenes)
    report = residual_probe(rows, rows)
    assert set(report) == set(np.unique(rows["type"]).tolist())
    for entry in report.values():
        assert {"history", "history+lidar", "history+map"} <= set(entry)
        assert entry["train"] == entry["test"] > 0
