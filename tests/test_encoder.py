"""Encoder (Sec. III-B): polyline encoders, kNN, local attention, the whole encoder."""
from dataclasses import replace
from unittest import mock

import numpy as np
import pytest
import torch
from test_inputs import moved

from mgtr_ref.inputs import config as input_config
from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.model import config as model_config
from mgtr_ref.model.encoder import MGTREncoder
from mgtr_ref.model.future_state import future_state_loss
from mgtr_ref.model.local_attention import (LocalAttentionLayer, allowed_from_knn,
                                            dense_attention, distances, knn, neighbour_mask,
                                            smallest)
from mgtr_ref.model.polyline_encoder import PolylineEncoder
from mgtr_ref.model.positional_encoding import sine_encoding


def test_polyline_encoder_ignores_order_and_padding():
    torch.manual_seed(0)
    enc = PolylineEncoder(5, 16, 8)
    pts = torch.randn(3, 6, 5)
    mask = torch.ones(3, 6, dtype=torch.bool)
    out = enc(pts, mask)
    perm = torch.randperm(6)
    torch.testing.assert_close(enc(pts[:, perm], mask), out)                     # order
    padded = torch.cat([pts, torch.randn(3, 4, 5) * 100], 1)                      # junk padding
    pad_mask = torch.cat([mask, torch.zeros(3, 4, dtype=torch.bool)], 1)
    torch.testing.assert_close(enc(padded, pad_mask), out)
    assert (enc(pts, torch.zeros_like(mask)) == 0).all()                           # empty -> 0


def test_knn_matches_brute_force():
    torch.manual_seed(1)
    pos = torch.rand(2, 50, 3) * 20
    mask = torch.rand(2, 50) > 0.2
    index, valid = knn(pos, mask, 8, chunk=16)
    for b in range(2):
        for i in range(50):
            if not mask[b, i]:
                assert not valid[b, i].any()
                continue
            d = torch.linalg.norm(pos[b] - pos[b, i], dim=-1).masked_fill(~mask[b], 1e9)
            expected = set(torch.argsort(d)[:8].tolist())
            assert set(index[b, i][valid[b, i]].tolist()) == expected


def test_tied_neighbours_go_to_the_lower_index_whatever_the_padding():
    """Points on a lattice tie at the k-th distance; the choice must not depend on padding
    or memory layout (it did with ``topk``: 11 of 106 neighbourhoods changed with padding)."""
    grid = torch.stack(torch.meshgrid(torch.arange(7.0), torch.arange(7.0), indexing="ij"), -1)
    pos = torch.cat([grid.reshape(1, 49, 2) * 3.5, torch.zeros(1, 49, 1)], -1)   # 3.5 m lattice
    mask = torch.ones(1, 49, dtype=torch.bool)
    index, valid = knn(pos, mask, 6)
    centre = 3 * 7 + 3                              # 4 neighbours at 3.5 m, 4 more at 4.95 m
    d = torch.linalg.norm(pos[0] - pos[0, centre], dim=-1)
    order = sorted(range(49), key=lambda j: (d[j].item(), j))           # distance, then index
    assert index[0, centre].tolist() == order[:6]
    padded = torch.cat([pos, torch.full((1, 30, 3), 1e3)], 1)
    more = torch.cat([mask, torch.zeros(1, 30, dtype=torch.bool)], 1)
    index2, valid2 = knn(padded, more, 6, chunk=5)
    assert torch.equal(index2[:, :49], index) and torch.equal(valid2[:, :49], valid)
    values, idx = smallest(torch.tensor([[2.0, 1.0, 1.0, float("inf"), 1.0, 0.0]]), 3)
    assert idx[0].tolist() == [5, 1, 2] and values[0].tolist() == [0, 1, 1]


def test_distances_are_computed_directly():
    """No |a|^2 + |b|^2 - 2ab cancellation: a centimetre apart, 3 km from the origin."""
    a = torch.tensor([[[3000.0, 3000.0]] * 30])
    b = a + torch.tensor([0.01, 0.0])
    expected = torch.linalg.norm(a.double() - b.double(), dim=-1)[0]
    torch.testing.assert_close(distances(a, b)[0].diagonal().double(), expected, rtol=1e-3,
                               atol=1e-5)


def test_local_attention_equals_dense_reference_on_the_same_neighbourhoods():
    torch.manual_seed(2)
    layer = LocalAttentionLayer(32, 4, 64, 0.0)
    x = torch.randn(2, 40, 32)
    pos = torch.rand(2, 40, 3) * 30
    mask = torch.ones(2, 40, dtype=torch.bool)
    mask[1, 30:] = False                                                           # padding
    x = x * mask[..., None]
    pe = sine_encoding(pos[..., :2], 32)
    index, valid = knn(pos, mask, 6)
    local = layer(x, pe, index, valid, mask, chunk=7)
    dense = dense_attention(layer, x, pe, mask, allowed_from_knn(index, valid, 40))
    torch.testing.assert_close(local, dense, atol=1e-5, rtol=1e-5)
    assert (local[1, 30:] == 0).all()
    # With k >= N the local layer is global attention.
    index, valid = knn(pos, mask, 40)
    torch.testing.assert_close(layer(x, pe, index, valid, mask),
                               dense_attention(layer, x, pe, mask), atol=1e-5, rtol=1e-5)


def test_sine_encoding_layout():
    pe = sine_encoding(torch.tensor([[0.0, 0.0], [1.0, 2.0]]), 8)
    assert pe.shape == (2, 8)
    torch.testing.assert_close(pe[0], torch.tensor([0.0, 1, 0, 1, 0, 1, 0, 1]))    # sin 0, cos 0


@pytest.fixture(scope="module")
def tiny_setup():
    from mgtr_ref.samples import make_intersection_scene

    scene = make_intersection_scene(0)
    inputs = input_config.tiny()
    torch.manual_seed(0)
    encoder = MGTREncoder(inputs, model_config.tiny()).eval()
    return scene, inputs, encoder


def test_extra_padding_changes_nothing(tiny_setup):
    scene, inputs, encoder = tiny_setup
    samples = scene_samples(scene, inputs)
    more = replace(inputs, num_map_tokens=inputs.num_map_tokens + 13,
                   num_lidar_tokens=inputs.num_lidar_tokens + 5)
    with torch.no_grad():
        a = encoder(collate(samples, inputs))
        b = encoder(collate(samples, more))                      # 18 extra padded tokens
        c = encoder(collate(samples[:1], inputs))                # another batch composition
    # the same neighbourhoods in the same order (ties broken by token order, not memory
    # layout): measured equal to the bit; before ties were ordered, 3e-4 apart
    torch.testing.assert_close(a.agent_tokens, b.agent_tokens, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(a.future_states, b.future_states, atol=1e-4, rtol=1e-5)
    torch.testing.assert_close(a.agent_tokens[:1, : c.agent_tokens.shape[1]], c.agent_tokens,
                               atol=1e-5, rtol=1e-5)


def test_moving_the_world_leaves_encoder_outputs_unchanged(tiny_setup):
    scene, inputs, encoder = tiny_setup
    other = moved(scene, -0.6, np.array([-40.0, 120.0, 1.0]))
    with torch.no_grad():
        a = encoder(collate(scene_samples(scene, inputs), inputs))
        b = encoder(collate(scene_samples(other, inputs), inputs))
    torch.testing.assert_close(a.agent_tokens, b.agent_tokens, atol=2e-3, rtol=1e-3)
    torch.testing.assert_close(a.future_states, b.future_states, atol=2e-2, rtol=1e-3)


def test_gradients_reach_every_parameter(tiny_setup):
    scene, inputs, _ = tiny_setup
    torch.manual_seed(0)
    encoder = MGTREncoder(inputs, model_config.tiny())
    batch = collate(scene_samples(scene, inputs), inputs)
    out = encoder(batch)
    loss = (future_state_loss(out.future_states, batch.agent_future, batch.agent_future_mask,
                              batch.agent_token_mask)
            + out.agent_tokens.square().mean() + out.tokens.square().mean())
    loss.backward()
    silent = [n for n, p in encoder.named_parameters() if p.grad is None or not p.grad.any()]
    assert silent == []


def test_future_state_loss_by_hand():
    pred = torch.zeros(1, 2, 3, 4)
    target = torch.ones(1, 2, 3, 4)
    mask = torch.tensor([[[True, True, False], [True, True, True]]])
    agents = torch.tensor([[True, False]])
    # Only agent 0, steps 0 and 1 count; each step's L1 over 4 channels is 4, summed: 8.
    assert future_state_loss(pred, target, mask, agents).item() == pytest.approx(8.0)
    # A second sample with two agents of 1 and 3 valid steps: (4 + 12) / 2 = 8 per agent;
    # the mean over samples is (8 + 8) / 2, and an agent without a valid step counts for nothing.
    pred2, target2 = torch.zeros(2, 3, 3, 4), torch.ones(2, 3, 3, 4)
    mask2 = torch.zeros(2, 3, 3, dtype=torch.bool)
    mask2[0, 0, :2] = True
    mask2[1, 0, :1], mask2[1, 1, :] = True, True
    agents2 = torch.ones(2, 3, dtype=torch.bool)
    assert future_state_loss(pred2, target2, mask2, agents2).item() == pytest.approx(8.0)


@pytest.mark.parametrize("case", ["mixed", "all_padded", "full", "rows_to_a_bucket"])
def test_polyline_encoder_fast_path_equals_its_reference(case):
    """The packed forward (non-empty polylines only, trailing padding cut, the first post
    layer split, rows padded to a bucket) equals the plain reference in values and gradients
    (fp32, 1e-5)."""
    from mgtr_ref.model.polyline_encoder import PolylineEncoder

    torch.manual_seed(0)
    enc = PolylineEncoder(7, 16, 8, pre_layers=2)
    rows = (7, 5) if case == "rows_to_a_bucket" else (3, 5)       # 35 rows: padded to 36
    points = torch.randn(*rows, 6, 7, requires_grad=True)
    mask = {"mixed": torch.rand(*rows, 6) < 0.5, "all_padded": torch.zeros(*rows, 6, dtype=bool),
            "full": torch.ones(*rows, 6, dtype=bool),
            "rows_to_a_bucket": torch.rand(*rows, 6) < 0.7}[case]
    if case == "mixed":
        mask[0, 0], mask[..., 4:] = False, False                      # an empty row, a tail
    if case == "rows_to_a_bucket":
        mask[..., 0] = True                                           # every row non-empty
    fast, ref = enc(points, mask), enc.reference(points, mask)
    torch.testing.assert_close(fast, ref, atol=1e-5, rtol=1e-5)
    params = [points, *enc.parameters()]
    g_fast = torch.autograd.grad(fast.square().sum(), params, allow_unused=True)
    g_ref = torch.autograd.grad(ref.square().sum(), params, allow_unused=True)
    for a, b in zip(g_fast, g_ref, strict=True):
        a = torch.zeros_like(b) if a is None else a
        b = torch.zeros_like(a) if b is None else b
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("case", ["padded", "all_padded", "k_at_least_n"])
def test_every_form_of_local_attention_equals_the_dense_reference(case):
    """The masked (fused kernel), spread and gathered forms equal the dense reference on the
    same neighbourhoods, in values and in gradients (fp32, 1e-5; a gradient to 1e-5 of its
    largest element, since a parameter's gradient sums thousands of terms), whatever the
    chunking: with padding, with a sample of padding only, and with k >= N."""
    torch.manual_seed(3)
    layer = LocalAttentionLayer(32, 4, 64, 0.0)
    n = 30
    x = torch.randn(3, n, 32, requires_grad=True)
    pos = torch.rand(3, n, 3) * 30
    mask = torch.ones(3, n, dtype=torch.bool)
    mask[1, 21:] = False
    if case == "all_padded":
        mask[2] = False
    pe = sine_encoding(pos[..., :2], 32)
    index, valid = knn(pos, mask, 40 if case == "k_at_least_n" else 5)

    def run(form):
        masked = form is None
        with mock.patch.object(LocalAttentionLayer, "_masked_form", lambda *a: masked), \
                mock.patch.object(LocalAttentionLayer, "_attend", form):
            return layer(x, pe, index, valid, mask, chunk=7)

    outputs = {"masked": run(None),
               "spread": run(LocalAttentionLayer._attend_spread),
               "gathered": run(LocalAttentionLayer._attend_gathered),
               "dense": dense_attention(layer, x, pe, mask, allowed_from_knn(index, valid, n))}
    params = [x, *layer.parameters()]
    probe = torch.randn(3, n, 32)                               # a loss with O(1) gradients
    grads = {name: torch.autograd.grad((out * probe).sum(), params)
             for name, out in outputs.items()}
    for name in ("masked", "spread", "gathered"):
        torch.testing.assert_close(outputs[name], outputs["dense"], atol=1e-5, rtol=1e-5)
        for a, b in zip(grads[name], grads["dense"], strict=True):
            torch.testing.assert_close(a, b, atol=1e-5 * max(1.0, b.abs().max().item()),
                                       rtol=1e-5)
        assert (outputs[name][~mask] == 0).all()


def test_neighbour_mask_holds_the_neighbourhoods_and_never_an_empty_row():
    """Each query's row allows exactly its valid neighbours; a query without any (padding)
    sees only itself, so that no kernel meets a row with nothing to attend to."""
    pos = torch.rand(2, 12, 3) * 10
    mask = torch.ones(2, 12, dtype=torch.bool)
    mask[1, 7:] = False
    index, valid = knn(pos, mask, 4)
    allowed = neighbour_mask(index, valid, 12)
    for b in range(2):
        for i in range(12):
            expected = set(index[b, i][valid[b, i]].tolist()) or {i}
            assert set(allowed[b, i].nonzero().flatten().tolist()) == expected


def test_local_attention_takes_the_form_that_keeps_no_more_memory(monkeypatch):
    """Without dropout on the weights: the masked form while N <= 2·k·d_h; while training
    with dropout, the spread form there; gathered (N·k·C kept) beyond, either way."""
    used = []
    for form in ("_attend_masked", "_attend_spread", "_attend_gathered"):
        monkeypatch.setattr(LocalAttentionLayer, form,
                            lambda self, *a, form=form: used.append(form[8:])
                            or torch.zeros(1, a[0].shape[2], 32))
    for p, training in ((0.0, True), (0.1, False), (0.1, True)):
        layer = LocalAttentionLayer(32, 4, 64, p).train(training)           # d_h = 8
        for n in (64, 65):                                                   # 2·k·d_h = 64
            x, index = torch.zeros(1, n, 32), torch.zeros(1, n, 4, dtype=torch.long)  # k = 4
            layer(x, x, index, index > 0, torch.ones(1, n, dtype=torch.bool), chunk=n)
    assert used == ["masked", "gathered", "masked", "gathered", "spread", "gathered"]


def test_shape_buckets():
    """Sizes below 17 stay; larger ones go up by at most 1/8 to values that are buckets."""
    from mgtr_ref.model.shapes import bucket, pad_rows

    assert [bucket(n) for n in (0, 1, 16, 17, 31, 33, 100, 1000)] == [0, 1, 16, 18, 32, 36,
                                                                      104, 1024]
    for n in range(1, 5000):
        assert n <= bucket(n) <= n * 9 / 8 and bucket(bucket(n)) == bucket(n)
    assert len({bucket(n) for n in range(1, 1025)}) == 16 + 8 * 6      # 8 per doubling
    padded = pad_rows(torch.ones(3, 2, dtype=torch.bool), 5)
    assert padded.shape == (5, 2) and padded[:3].all() and not padded[3:].any()


def test_batches_of_other_sizes_give_encoder_shapes_from_few_buckets(tiny_setup):
    """The sizes that change with the batch (agents, non-empty polylines, tokens of each
    granularity) come in buckets, so matrix shapes repeat from batch to batch."""
    from mgtr_ref.inputs.sample import AGENT_STEP
    from mgtr_ref.model.shapes import bucket

    scene, inputs, encoder = tiny_setup
    samples = scene_samples(scene, inputs)
    seen = []
    hooks = [m.register_forward_pre_hook(lambda _, x: seen.append(x[0].shape[0]))
             for m in (encoder.agent_encoder.pre[0], *(e.pre[0] for e in encoder.map_encoders),
                       *(m[0] for m in encoder.lidar_mlps))]
    with torch.no_grad():
        for n in (1, 2, 3, 4):
            batch = collate(samples[:n], inputs)
            assert batch.agent_types.shape[1] % AGENT_STEP == 0
            encoder(batch)
    for h in hooks:
        h.remove()
    assert seen and all(bucket(rows) == rows for rows in seen)


def test_the_lidar_input_scale_multiplies_each_part_of_the_voxel_feature(tiny_setup):
    """``lidar_input_scale`` (learned features, class one-hot, centre) acts as if the 57-d
    features had been scaled part by part before the voxel MLPs, and (1, 1, 1) changes
    nothing."""
    from mgtr_ref.lidar_net.extractor import CENTRE_SLICE, CLASS_SLICE, FEATURE_SLICE

    scene, inputs, encoder = tiny_setup
    batch = collate(scene_samples(scene, inputs), inputs)
    assert batch.lidar_token_mask.any()
    scaled = MGTREncoder(inputs, replace(model_config.tiny(),
                                         lidar_input_scale=(0.25, 3.0, 0.05))).eval()
    scaled.load_state_dict(encoder.state_dict())             # the scale is no weight
    by_hand = batch.lidar_features.clone()
    for part, factor in ((FEATURE_SLICE, 0.25), (CLASS_SLICE, 3.0), (CENTRE_SLICE, 0.05)):
        by_hand[..., part] *= factor
    with torch.no_grad():
        expected = encoder(replace(batch, lidar_features=by_hand)).tokens
        torch.testing.assert_close(scaled(batch).tokens, expected, atol=1e-6, rtol=1e-6)
        assert not torch.allclose(scaled(batch).tokens, encoder(batch).tokens, atol=1e-3)
