"""MGTR in one page (``mgtr_ref/one_page.py``) is the package's model: given the package's
weights and inputs it computes the same per-layer outputs, predictions, loss and gradients;
it stands alone (torch, NumPy and the standard library) in at most 500 lines; its shipped
inputs are what the package writes today, and its hyperparameters are the ``tiny`` preset's."""
import ast
from dataclasses import fields

import numpy as np
import pytest
import torch

from mgtr_ref import one_page
from mgtr_ref.course import ONE_PAGE_INPUTS, one_page_inputs
from mgtr_ref.inputs.sample import Batch
from mgtr_ref.model.inference import select_modes
from mgtr_ref.model.mgtr import MGTR, tiny
from mgtr_ref.training import learning_rate

SOURCE = one_page.__file__


@pytest.fixture(scope="module")
def town():
    """The shipped inputs as the one-page model reads them, and as a package ``Batch``."""
    arrays, goals = one_page.load_inputs()
    with np.load(ONE_PAGE_INPUTS) as f:
        ids = list(f["scenario_id"])
    batch = Batch(scenario_id=ids, **arrays)
    return arrays, goals, batch


@pytest.fixture(scope="module")
def models(town):
    """The package's tiny model (seed 0) and the one-page model holding its weights."""
    _, goals, _ = town
    torch.manual_seed(0)
    package = MGTR(tiny(), goals).eval()
    page = one_page.MGTR(one_page.Config(), goals).eval()
    page.load_state_dict(package.state_dict(), strict=True)   # every name and shape agrees
    return package, page


def test_it_stands_alone_in_one_page():
    tree = ast.parse(open(SOURCE, encoding="utf-8").read())
    imported = {alias.name.split(".")[0] for node in ast.walk(tree)
                if isinstance(node, ast.Import) for alias in node.names}
    imported |= {node.module.split(".")[0] for node in ast.walk(tree)
                 if isinstance(node, ast.ImportFrom) and node.module}
    assert imported <= {"__future__", "argparse", "math", "time", "dataclasses", "pathlib",
                        "numpy", "torch"}, imported
    assert sum(1 for _ in open(SOURCE, encoding="utf-8")) <= 500


def test_its_config_is_the_tiny_preset():
    c, t = one_page.Config(), tiny()
    enc, dec, inp, tr = t.encoder, t.decoder, t.inputs, t.train
    assert (c.d, c.heads, c.encoder_layers, c.neighbours, c.ffn) == (
        enc.d_model, enc.num_heads, enc.num_layers, enc.num_neighbors, enc.ffn_dim)
    assert (c.agent_hidden, c.map_hidden, c.lidar_hidden, c.future_hidden) == (
        enc.agent_hidden, enc.map_hidden, enc.lidar_hidden, enc.future_hidden)
    assert (enc.agent_pre_layers, enc.map_pre_layers, enc.dropout, dec.dropout) == (1, 3, 0, 0)
    assert enc.lidar_input_scale == (1.0, 1.0, 1.0)            # the voxel features as given
    assert (c.goals, c.decoder_layers, c.ffn, c.stride, c.steps, c.modes) == (
        dec.num_goals, dec.num_layers, dec.ffn_dim, dec.trajectory_stride, dec.future_steps,
        dec.num_modes)
    assert (c.motion_map, c.trajectory_map, c.motion_lidar, c.trajectory_lidar) == (
        dec.num_motion_map_tokens, dec.num_trajectory_map_tokens,
        dec.num_motion_lidar_tokens, dec.num_trajectory_lidar_tokens)
    assert dec.nms_distance == (c.nms_distance,) * 3 and dec.anchor == "kinematic"
    assert (c.map_granularities, c.lidar_granularities) == (
        inp.num_map_granularities, inp.num_lidar_granularities)
    assert (c.search_horizon, inp.context_search) == (inp.search_horizon, "motion_aware")
    assert (c.velocity_weight, t.loss.position_weight, t.loss.assignment) == (
        t.loss.velocity_weight, 0.0, "nearest_goal")
    assert (t.loss.gmm_weight, t.loss.cls_weight, t.loss.aux_weight) == (1, 1, 1)
    assert (c.learning_rate, c.weight_decay, c.epochs, c.grad_clip) == (
        tr.learning_rate, tr.weight_decay, tr.epochs, tr.grad_clip)
    assert tr.batch_size >= 35 and tr.decay_factor == 0.5    # the whole town in one batch
    assert [one_page.learning_rate(c, e) for e in range(c.epochs + 50)] == \
        [learning_rate(t, e) for e in range(c.epochs + 50)]


def test_its_shipped_inputs_are_what_the_package_writes():
    shipped = np.load(ONE_PAGE_INPUTS)
    fresh = one_page_inputs()
    assert sorted(shipped.files) == sorted(fresh)
    assert sorted(fresh) == sorted([f.name for f in fields(Batch)] + ["goals"])
    for name, value in fresh.items():   # floats to rounding: the LiDAR extractor's sums
        assert shipped[name].dtype == value.dtype, name          # may split by CPU and thread
        if value.dtype.kind == "f":
            np.testing.assert_allclose(shipped[name], value, rtol=1e-5, atol=1e-5, err_msg=name)
        else:
            np.testing.assert_array_equal(shipped[name], value, err_msg=name)


def test_it_computes_the_package_model(town, models):
    """Every layer's logits and GMM parameters, the encoder's tokens, and the 6 trajectories
    NMS keeps, from the same weights and inputs."""
    arrays, _, batch = town
    package, page = models
    with torch.no_grad():
        enc, dec = package(batch)
        mine, logits, trajectories = page(arrays)
    torch.testing.assert_close(mine["tokens"], enc.tokens, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(mine["agents"], enc.agent_tokens, atol=1e-5, rtol=1e-5)
    for j in range(len(dec.logits)):
        torch.testing.assert_close(logits[j], dec.logits[j], atol=1e-4, rtol=1e-5)
        torch.testing.assert_close(trajectories[j], dec.trajectories[j], atol=1e-4, rtol=1e-5)
    xy, probs = one_page.predict(page, arrays, one_page.Config())
    ref_xy, ref_probs = select_modes(dec.logits[-1], dec.trajectories[-1],
                                     batch.agent_types[:, 0], package.config.decoder.nms_distance,
                                     package.config.decoder.num_modes)
    torch.testing.assert_close(xy, ref_xy, atol=1e-4, rtol=1e-5)
    torch.testing.assert_close(probs, ref_probs, atol=1e-5, rtol=1e-5)


def test_its_loss_and_gradients_are_the_packages(town, models):
    arrays, _, batch = town
    package, page = models
    package.zero_grad()
    page.zero_grad()
    expected = package.loss(batch)["total"]
    value = one_page.loss(page, arrays, one_page.Config())
    torch.testing.assert_close(value, expected, atol=1e-3, rtol=1e-6)
    expected.backward()
    value.backward()
    theirs = dict(package.named_parameters())
    for name, p in page.named_parameters():
        assert p.grad is not None and theirs[name].grad is not None, name
        torch.testing.assert_close(p.grad, theirs[name].grad, atol=1e-4, rtol=1e-3, msg=name)


def test_its_training_lowers_the_loss(town):
    """A few full-batch steps of ``one_page.train`` from its own initialisation."""
    arrays, goals, _ = town
    said = []
    model = one_page.train(arrays, goals, epochs=12, say=said.append)
    first = float(said[0].split()[-1])
    assert one_page.loss(model, arrays, one_page.Config()).item() < 0.8 * first
