"""Decoder, losses, inference and the whole model (Sec. III-C, III-D), training and commands."""
import copy
from dataclasses import replace
import json
import warnings

import numpy as np
import pytest
import torch

from mgtr_ref.cli import main
from mgtr_ref.inputs.agent_polylines import VELOCITY
from mgtr_ref.inputs.frames import AgentFrame
from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.model.decoder import nearest_to_points
from mgtr_ref.model.inference import nms, to_world
from mgtr_ref.model.intention_goals import compute_goals, endpoints_by_type
from mgtr_ref.model.losses import assign_modes, gmm_nll, mgtr_loss
from mgtr_ref.model.mgtr import ABLATION_ROWS, MGTR, ablation, paper, tiny
from mgtr_ref.predictions import Predictions
from mgtr_ref.runtime import Precision, autocast
from mgtr_ref.training import load_checkpoint

SAMPLES = "data_samples/handmade_intersection.tfrecord"
TOWN = "data_samples/town/samples.tfrecord-00000-of-00001"


def test_gmm_nll_equals_torch_distributions():
    torch.manual_seed(0)
    mu, target = torch.randn(5, 3, 2) * 3, torch.randn(5, 3, 2) * 3
    log_s = torch.rand(5, 3, 2) * 2 - 1                                  # within the clip range
    rho = torch.rand(5, 3) * 0.8 - 0.4
    params = torch.cat([mu, log_s, rho[..., None]], -1)
    s = log_s.exp()
    cov = torch.stack([torch.stack([s[..., 0] ** 2, rho * s[..., 0] * s[..., 1]], -1),
                       torch.stack([rho * s[..., 0] * s[..., 1], s[..., 1] ** 2], -1)], -2)
    ref = -torch.distributions.MultivariateNormal(mu, cov).log_prob(target)   # (5, 3)
    mask = torch.tensor([[1, 1, 0]] * 5, dtype=torch.float32)
    torch.testing.assert_close(gmm_nll(params, target, mask), (ref * mask).sum(-1))


def brute_force_nms(probs, ends, threshold, m):
    picks, alive = [], list(range(len(probs)))
    for _ in range(m):
        pool = [i for i in alive if i not in picks] or [i for i in range(len(probs))
                                                         if i not in picks]
        best = max(pool, key=lambda i: (probs[i], -i))
        picks.append(best)
        alive = [i for i in alive if np.linalg.norm(ends[i] - ends[best]) > threshold]
    return picks


def test_nms_against_brute_force():
    rng = np.random.default_rng(0)
    for trial in range(20):
        k = int(rng.integers(6, 20))
        probs = rng.dirichlet(np.ones(k))
        ends = rng.normal(size=(k, 2)) * (2 if trial % 2 else 8)
        got = nms(torch.tensor(probs)[None], torch.tensor(ends)[None],
                  torch.tensor([2.5]), 6)[0].tolist()
        assert got == brute_force_nms(probs, ends, 2.5, 6)
        assert len(set(got)) == 6                                          # never a duplicate


def test_trajectory_aware_search_picks_tokens_near_the_path():
    torch.manual_seed(1)
    tokens = torch.rand(1, 200, 2) * 100
    mask = torch.ones(1, 200, dtype=torch.bool)
    mask[0, 150:] = False
    path = torch.stack([torch.linspace(0, 100, 8), torch.full((8,), 50.0)], -1)[None, None]
    member = nearest_to_points(tokens, mask, path, 10)                   # (1, 1, 200)
    d = torch.cdist(tokens[0], path[0, 0]).amin(1).masked_fill(~mask[0], 1e9)
    assert set(member[0, 0].nonzero()[:, 0].tolist()) == set(torch.argsort(d)[:10].tolist())
    # Asking for more tokens than there are valid ones gives exactly the valid ones.
    assert member.shape == (1, 1, 200)
    assert torch.equal(nearest_to_points(tokens, mask, path, 500)[0, 0], mask[0])


def _decoder_keys(model, batch):
    """γ of every query of the first decoder layer, and the encoder output."""
    with torch.no_grad():
        enc = model.encoder(batch)
        velocity = batch.agent_features[:, 0, -1, VELOCITY]
        centres = [model.decoder.search_centre(velocity, kind) for kind in ("map", "lidar")]
        path = model.decoder.goals_for(batch.agent_types[:, 0])[:, :, None]
        return model.decoder.context_keys(enc, centres, path), enc


def test_decoder_keys_are_a_set_with_a_budget_per_kind(town_batch):
    """Every agent once (the target's token not twice), map and LiDAR each within their own
    θ + η budget, and the keys of one kind independent of whether the other kind exists."""
    model, batch = town_batch
    keys, enc = _decoder_keys(model, batch)                              # (B, K, N) bool
    a, m, cfg = enc.num_agents, enc.num_map, model.config.decoder
    assert keys.dtype == torch.bool and keys.shape[-1] == enc.tokens.shape[1]
    assert torch.equal(keys[..., :a], enc.mask[:, None, :a].expand_as(keys[..., :a]))
    assert not (keys & ~enc.mask[:, None]).any()                          # never a padded token
    assert (keys[..., a: a + m].sum(-1) <= cfg.num_motion_map_tokens
            + cfg.num_trajectory_map_tokens).all()
    assert (keys[..., a + m:].sum(-1) <= cfg.num_motion_lidar_tokens
            + cfg.num_trajectory_lidar_tokens).all()
    assert keys[..., a + m:].any()                                        # LiDAR is reached
    # The same model without LiDAR tokens keeps exactly the same agent and map keys.
    no_lidar = copy.deepcopy(batch)
    no_lidar.lidar_token_mask = torch.zeros_like(batch.lidar_token_mask)
    keys_without, _ = _decoder_keys(model, no_lidar)
    assert torch.equal(keys_without[..., : a + m], keys[..., : a + m])


def test_decoder_keys_equal_a_python_set_union(town_batch):
    """The mask is the union agents ∪ θ ∪ η computed independently, key by key (tokens at
    the same distance as the last one chosen may go either way: map polylines of the two
    granularities can share a centre)."""
    model, batch = town_batch
    keys, enc = _decoder_keys(model, batch)
    a, m, cfg = enc.num_agents, enc.num_map, model.config.decoder
    xy = enc.positions[..., :2].double()
    velocity = batch.agent_features[:, 0, -1, VELOCITY]
    centres = [model.decoder.search_centre(velocity, kind).double() for kind in ("map", "lidar")]
    goals = model.decoder.goals_for(batch.agent_types[:, 0]).double()
    eps = 1e-3
    for b in range(keys.shape[0]):
        assert set(keys[b, 0, :a].nonzero()[:, 0].tolist()) == set(
            enc.mask[b, :a].nonzero()[:, 0].tolist())
        for q in (0, keys.shape[1] - 1):
            for lo, hi, n_theta, n_eta, centre in (
                    (a, a + m, cfg.num_motion_map_tokens, cfg.num_trajectory_map_tokens,
                     centres[0]),
                    (a + m, xy.shape[1], cfg.num_motion_lidar_tokens,
                     cfg.num_trajectory_lidar_tokens, centres[1])):
                real = [i for i in range(lo, hi) if enc.mask[b, i]]
                d_theta = {i: float((xy[b, i] - centre[b]).norm()) for i in real}
                d_eta = {i: float((xy[b, i] - goals[b, q]).norm()) for i in real}
                r_theta = sorted(d_theta.values())[min(n_theta, len(real)) - 1]
                r_eta = sorted(d_eta.values())[min(n_eta, len(real)) - 1]
                sure = {i for i in real if d_theta[i] < r_theta - eps or d_eta[i] < r_eta - eps}
                maybe = {i for i in real if d_theta[i] <= r_theta + eps
                         or d_eta[i] <= r_eta + eps}
                got = set(keys[b, q, lo:hi].nonzero()[:, 0].add(lo).tolist())
                assert sure <= got <= maybe, (b, q, lo, sorted(got - maybe), sorted(sure - got))


def test_assignment_rules():
    goals = torch.tensor([[[0.0, 0.0], [10.0, 0.0], [20.0, 5.0]]])
    future = torch.zeros(1, 4, 4)
    future[0, :, 0] = torch.tensor([3.0, 6.0, 9.0, 30.0])
    mask = torch.tensor([[True, True, True, False]])                     # end at x = 9
    traj = torch.zeros(1, 3, 4, 7)
    traj[0, 2, :, 0] = torch.tensor([3.0, 6.0, 9.0, 0.0])                # mode 2 fits best
    assert assign_modes("nearest_goal", goals, traj, future, mask).item() == 1
    assert assign_modes("best_mode", goals, traj, future, mask).item() == 2


def test_to_world_inverts_the_agent_frame():
    frame = AgentFrame(np.array([5.0, -3.0, 0.0]), 2.0)
    world = np.random.default_rng(0).normal(size=(4, 2)) * 10
    local = frame.points(np.c_[world, np.zeros(4)])[:, :2]
    back = to_world(torch.tensor(local)[None], torch.tensor(frame.origin)[None],
                    torch.tensor([frame.heading]))
    np.testing.assert_allclose(back[0].numpy(), world, atol=1e-4)


@pytest.fixture(scope="module")
def tiny_model(sample_scene):
    from mgtr_ref.io import read_scenarios

    cfg = tiny()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        goals = compute_goals(endpoints_by_type(read_scenarios(SAMPLES)), cfg.decoder.num_goals)
    torch.manual_seed(0)
    return MGTR(cfg, goals), collate(scene_samples(sample_scene, cfg.inputs), cfg.inputs)


@pytest.fixture(scope="module", params=["motion_aware_search", "multi_granular_lidar"])
def town_batch(request):
    """An untrained tiny model and a batch of 8 sample-town targets (with LiDAR), in the row
    with the motion-aware search (one centre) and in the row before it (map 30 m ahead,
    LiDAR around the agent)."""
    from mgtr_ref.io import read_scenarios

    cfg = ablation(tiny(), request.param)
    scenes = read_scenarios(TOWN)[:3]
    torch.manual_seed(0)
    goals = torch.randn(3, cfg.decoder.num_goals, 2) * 20
    samples = [s for scene in scenes for s in scene_samples(scene, cfg.inputs)][:8]
    return MGTR(cfg, goals).eval(), collate(samples, cfg.inputs)


def test_decoder_outputs_have_the_documented_shapes(tiny_model):
    model, batch = tiny_model
    model.eval()
    with torch.no_grad():
        enc, dec = model(batch)
    b, k, t = len(batch.scenario_id), model.config.decoder.num_goals, 80
    assert len(dec.logits) == model.config.decoder.num_layers
    for logits, traj in zip(dec.logits, dec.trajectories, strict=True):
        assert logits.shape == (b, k) and traj.shape == (b, k, t, 7)
        assert torch.isfinite(logits).all() and torch.isfinite(traj).all()
    pred = model.predict(batch)
    assert pred.trajectory.shape == (b, 6, 80, 2)
    np.testing.assert_allclose(pred.score.sum(1), 1.0, rtol=1e-5)


@pytest.mark.parametrize("anchor", ["line", "previous", "kinematic"])
def test_decoder_means_start_from_their_anchor(tiny_model, anchor):
    """With the regression heads' mean outputs zeroed, a layer's means are its anchor exactly:
    the straight line to the query position ("line"), the previous layer's means
    ("previous", every layer after the first), or the path that leaves with the target's
    current velocity and ends at the query position ("kinematic")."""
    model, batch = tiny_model
    model = copy.deepcopy(model).eval()
    model.decoder.config = replace(model.decoder.config, anchor=anchor)
    for head in model.decoder.reg_heads:
        last = head[-1]
        with torch.no_grad():
            last.weight.view(80, 7, -1)[:, :2] = 0
            last.bias.view(80, 7)[:, :2] = 0
    with torch.no_grad():
        dec = model(batch)[1]
    s = (torch.arange(1, 81) / 80)[:, None]                                 # (T, 1)
    velocity = batch.agent_features[:, 0, -1, VELOCITY][:, None, None]      # (B, 1, 1, 2)
    for j, (q, traj) in enumerate(zip(dec.query_positions, dec.trajectories, strict=True)):
        if anchor == "previous" and j:
            expected = dec.trajectories[j - 1][..., :2]
        elif anchor == "kinematic":
            expected = s ** 2 * q[:, :, None] + 8.0 * s * (1 - s) * velocity
        else:
            expected = s * q[:, :, None]
        torch.testing.assert_close(traj[..., :2], expected)
    with pytest.raises(ValueError, match="anchor"):
        replace(model.decoder.config, anchor="goal")


def test_kinematic_anchor_holds_constant_speed_and_uniform_braking(tiny_model):
    """The kinematic anchor of a query placed where constant velocity ends (``q = v T``) is
    constant velocity; placed at half of it, the uniform braking to rest that ends there; any
    anchor leaves with the current velocity (its first 0.1 s step is ``v · 0.1 s`` to first
    order) and ends on its query."""
    model, _ = tiny_model
    v = torch.tensor([[8.0, -1.5], [0.0, 0.0], [3.0, 0.4]])                 # (B, 2) m/s
    t = torch.arange(1, 81) / 10.0                                          # s
    cv = t[None, :, None] * v[:, None]                                      # (B, T, 2)
    braking = (t - t ** 2 / 16.0)[None, :, None] * v[:, None]               # rest at 8 s
    q = torch.stack([8.0 * v, 4.0 * v, torch.tensor([[20.0, 5.0]] * 3)], 1)  # (B, 3, 2)
    path = model.decoder.kinematic_anchor(q, v)                              # (B, 3, T, 2)
    torch.testing.assert_close(path[:, 0], cv)
    torch.testing.assert_close(path[:, 1], braking)
    torch.testing.assert_close(path[:, :, -1], q)
    first = path[:, :, 0] / 0.1                                             # m/s over 0.1 s
    torch.testing.assert_close(first, v[:, None].expand_as(first), atol=0.35, rtol=0.05)


def test_position_term_is_the_l1_of_the_assigned_modes_positions(tiny_model):
    """``position_weight``: the L1 of the assigned mode's means against the truth, summed over
    valid steps, averaged over samples and layers, added to the total with its weight."""
    model, batch = tiny_model
    model = copy.deepcopy(model).eval()
    with torch.no_grad():
        enc, dec = model(batch)
        goals = model.decoder.goals_for(batch.agent_types[:, 0])
        off = mgtr_loss(batch, enc, dec, goals, model.config.loss)
        on = mgtr_loss(batch, enc, dec, goals, replace(model.config.loss, position_weight=0.5))
    future, mask = batch.agent_future[:, 0], batch.agent_future_mask[:, 0]
    has = mask.any(1)
    by_layer = []
    for traj in dec.trajectories:
        mode = assign_modes("nearest_goal", goals, traj, future, mask)
        chosen = traj[torch.arange(len(mode)), mode, :, :2]
        l1 = ((chosen - future[..., :2]).abs().sum(-1) * mask).sum(-1)
        by_layer.append(l1[has].mean())
    torch.testing.assert_close(on["position"], torch.stack(by_layer).mean())
    torch.testing.assert_close(on["total"], off["total"] + 0.5 * on["position"])


def test_every_parameter_gets_a_gradient(tiny_model):
    model, batch = tiny_model
    model.train()
    model.zero_grad()
    model.loss(batch)["total"].backward()
    silent = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.any()]
    assert silent == []


def test_fused_attention_paths_equal_the_written_out_ones(tiny_model):
    """Without dropout the encoder's local attention and the decoder's cross-attention run in
    the fused kernel; the whole model's loss and every gradient equal those of the written-out
    forms (spread attention, softmax and product) to 1e-5 (fp32), padding and all."""
    from unittest import mock

    from mgtr_ref.model.attention import masked_attention, merge_heads, split_heads
    from mgtr_ref.model.decoder import DecoderLayer
    from mgtr_ref.model.local_attention import LocalAttentionLayer

    model, batch = tiny_model
    model.train()
    assert model.config.encoder.dropout == 0 and model.config.decoder.dropout == 0

    def loss_and_grads():
        model.zero_grad()
        loss = model.loss(batch)["total"]
        loss.backward()
        return loss.detach(), [p.grad.clone() for p in model.parameters()]

    def written_out(self, query, context, keys):
        q, k, v = (split_heads(f(x), self.h) for f, x in ((self.cross_q, query),
                                                          (self.cross_k, context),
                                                          (self.cross_v, context)))
        return self.cross_o(merge_heads(masked_attention(q, k, v, keys[:, None])))

    fused, fused_grads = loss_and_grads()
    with mock.patch.object(LocalAttentionLayer, "_masked_form", lambda *a: False), \
            mock.patch.object(DecoderLayer, "cross_attention", written_out):
        plain, plain_grads = loss_and_grads()
    torch.testing.assert_close(fused, plain, atol=1e-5, rtol=1e-5)
    for a, b in zip(fused_grads, plain_grads, strict=True):
        torch.testing.assert_close(a, b, atol=1e-5 * max(1.0, b.abs().max().item()), rtol=1e-5)


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_one_batch_can_be_overfit(tiny_model, precision):
    """300 steps on one batch of 4 targets: the most probable mode ends within 1 m of every
    true endpoint, and the GMM term has fallen below a perfect 1 m fit's NLL."""
    model, batch = tiny_model
    torch.manual_seed(0)
    model = MGTR(model.config, model.decoder.goals)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    for _ in range(300):
        with autocast(Precision(precision, ""), "cpu"):
            loss = model.loss(batch)
        opt.zero_grad()
        loss["total"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        opt.step()
    model.eval()
    with torch.no_grad():
        _, dec = model(batch)
    goals = model.decoder.goals_for(batch.agent_types[:, 0])
    assigned = assign_modes("nearest_goal", goals, dec.trajectories[-1],
                            batch.agent_future[:, 0], batch.agent_future_mask[:, 0])
    assert torch.equal(dec.logits[-1].argmax(1), assigned)               # classified right
    end = dec.trajectories[-1][torch.arange(len(assigned)), assigned, -1, :2]
    error = (end - batch.agent_future[:, 0, -1, :2]).norm(dim=-1)
    assert (error < 1.0).all(), error
    # NLL of N(y | y + 1 m, σ = 1 m) per step, over 80 steps: log 2π + 1/2 = 2.34 each.
    assert loss["gmm"].item() < 80 * 2.34, loss


def test_ablation_rows(sample_scene):
    cfgs = {row: ablation(tiny(), row) for row in ABLATION_ROWS}
    assert cfgs["baseline"].inputs.map_polyline_points == (20,)
    assert cfgs["baseline"].inputs.num_lidar_tokens == 0 and not cfgs["baseline"].encoder.use_lidar
    assert cfgs["baseline"].inputs.context_search == "fixed_offset"
    assert cfgs["multi_granular_map"].inputs.map_polyline_points == (10, 20)
    assert cfgs["multi_granular_lidar"].encoder.use_lidar
    assert cfgs["motion_aware_search"].inputs.context_search == "motion_aware"
    for cfg in cfgs.values():  # every row runs
        model = MGTR(cfg, np.zeros((3, cfg.decoder.num_goals, 2), np.float32))
        batch = collate(scene_samples(sample_scene, cfg.inputs), cfg.inputs)
        assert torch.isfinite(model.loss(batch)["total"])


def test_paper_preset_forward_and_backward_on_one_scene(sample_scene):
    cfg = paper()
    torch.manual_seed(0)
    model = MGTR(cfg, np.random.default_rng(0).normal(size=(3, 64, 2)).astype(np.float32) * 20)
    batch = collate(scene_samples(sample_scene, cfg.inputs), cfg.inputs)
    loss = model.loss(batch)["total"]
    loss.backward()
    assert torch.isfinite(loss)
    assert sum(p.numel() for p in model.parameters()) > 10_000_000


def test_train_predict_describe_commands(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--preset", "tiny", "--data", SAMPLES, "--out", str(run),
                 "--epochs", "2"]) == 0
    assert (run / "last.pt").exists()
    model = load_checkpoint(run / "last.pt")
    assert [h["epoch"] for h in model.history] == [1, 2]
    out = tmp_path / "p.npz"
    assert main(["predict", "--checkpoint", str(run / "last.pt"), "--data", SAMPLES,
                 "--out", str(out), "--png", str(tmp_path / "png")]) == 0
    pred = Predictions.load(out)
    assert pred.trajectory.shape == (12, 6, 80, 2)
    from mgtr_ref.io import read_scenarios
    expected = [r.track_index for s in read_scenarios(SAMPLES) for r in s.tracks_to_predict]
    assert pred.track_index.tolist() == expected
    assert len(list((tmp_path / "png").glob("*.png"))) == 3
    assert main(["evaluate", "--predictions", str(out), "--data", SAMPLES, "--json"]) == 0
    capsys.readouterr()
    assert main(["describe", "--preset", "tiny", "--json"]) == 0
    described = json.loads(capsys.readouterr().out)
    assert described["total_parameters"] == sum(described["parameters"].values())
    assert set(described["config"]) == {"inputs", "encoder", "decoder", "loss", "train"}


def test_checkpoint_loading_refuses_pickled_objects(tmp_path):
    path = tmp_path / "bad.pt"
    torch.save({"config": object.__new__(Predictions)}, path)
    with pytest.raises(ValueError, match="not a weights-only MGTR checkpoint"):
        load_checkpoint(path)


def test_learning_rate_halves_four_times_from_epoch_22():
    """Sec. IV-B as MTR reads it: 1e-4 for epochs 0-21, then halved at 22, 24, 26 and 28."""
    from mgtr_ref.training import learning_rate

    rates = [learning_rate(paper(), e) for e in range(30)]
    assert rates[:22] == [1e-4] * 22
    assert rates[22:] == pytest.approx([5e-5, 5e-5, 2.5e-5, 2.5e-5, 1.25e-5, 1.25e-5,
                                        6.25e-6, 6.25e-6])


def test_goal_rows_and_nms_radii_share_one_type_mapping():
    """UNSET and OTHER use the vehicle goals and the vehicle NMS radius, both by one rule."""
    from mgtr_ref.model.inference import select_modes
    from mgtr_ref.model.intention_goals import goal_type_index

    types = torch.tensor([0, 1, 2, 3, 4])
    assert goal_type_index(types).tolist() == [0, 0, 1, 2, 0]
    goals = torch.arange(3.0)[:, None, None].expand(3, 4, 2)
    model = MGTR(tiny(), torch.randn(3, 8, 2))
    model.decoder.goals = goals.clone()
    assert model.decoder.goals_for(types)[:, 0, 0].tolist() == [0.0, 0.0, 1.0, 2.0, 0.0]
    # Two candidates 3 m apart: the vehicle radius (5 m here) suppresses, the others (1 m) not.
    # Candidates ending at 0, 3 and 10 m: the second pick is 10 m where the 3 m one is
    # suppressed (radius 5 m), and 3 m where it is not (radius 1 m).
    traj3 = torch.zeros(5, 3, 80, 7)
    traj3[:, 1, -1, 0], traj3[:, 2, -1, 0] = 3.0, 10.0
    logits3 = torch.tensor([[2.0, 1.0, 0.0]]).expand(5, 3)
    xy, _ = select_modes(logits3, traj3, types, (5.0, 1.0, 1.0), 2)
    second = xy[:, 1, -1, 0].tolist()
    assert second == [10.0, 10.0, 3.0, 3.0, 10.0]


def test_rows_without_lidar_build_no_lidar_parameters():
    counts = {row: sum(p.numel() for n, p in MGTR(ablation(tiny(), row),
                                                   torch.zeros(3, 8, 2)).named_parameters()
                       if "lidar" in n) for row in ABLATION_ROWS}
    assert counts["baseline"] == counts["multi_granular_map"] == 0
    assert counts["multi_granular_lidar"] == counts["motion_aware_search"] > 0


def test_goals_of_a_small_split_are_distinct():
    """A type with fewer endpoints than K keeps its distinct endpoints as goals, filled with
    pooled K-means centres, and no goal repeats (equal goals make inseparable queries)."""
    vehicle = np.array([[12.2, 0.0]] * 3 + [[25.0, 28.0], [24.0, 37.0], [21.0, 33.0]])
    rng = np.random.default_rng(0)
    endpoints = {1: vehicle, 2: rng.normal(size=(40, 2)) * 5, 3: np.array([[40.0, 0.0]])}
    with pytest.warns(UserWarning, match="filling"):
        goals = compute_goals(endpoints, k=8)
    for row in goals:
        assert len(np.unique(row, axis=0)) == 8
    assert {tuple(p) for p in vehicle.astype(np.float32)} <= {tuple(p) for p in goals[0]}
