"""What a trained model uses: its predictions with each kind of token taken away, how far each
decoder layer moves its modes, and the share of each loss term.

A Table III step can only show that a component helps if the model uses what the component
gives it. These measurements say whether it does, on any checkpoint and any scenes:

* ``without(batch, kind)``: the batch with every token of one kind removed, as if the scene had
  none: ``"agents"`` (every agent but the target), ``"map"`` or ``"lidar"``. Their token masks
  are cleared, so they take part in nothing (not in the encoder's kNN, not in the decoder's keys;
  tested: their values then change nothing).
* ``prediction_change(model, batch, kind)``: per sample, how far the last layer's ``K`` modes
  move when ``kind`` is removed, the endpoint displacement of each mode weighted by the full
  model's mode probabilities, ``Σ_k p_k ‖μ_k(T) − μ'_k(T)‖`` (metres), and the total variation
  between the two mode distributions, ``½ Σ_k |p_k − p'_k|``.
* ``layer_refinement(model, batch)``: per decoder layer, the median distance of the modes'
  endpoints from the query position the layer started from (the intention goal at layer 1, the
  previous layer's endpoint after) and from their goal, and the endpoint error of the mode that
  learns each sample (the nearest goal's, ``mgtr_ref.model.losses.assign_modes``) beside the
  bare goal's. A decoder that refines moves its modes towards the truth; one that scores fixed
  paths leaves them near the goals.
* ``loss_shares(model, batch)``: each weighted term of the loss (Sec. III-D) and its share of
  the sum of their magnitudes (the GMM term, a true NLL, can be negative).
* ``token_reach(model, batch)``: what the model can see at all, per sample: how far the map
  and LiDAR tokens reach from the search centre, how near the nearest map token is to the
  target, whether the target's own token receives LiDAR information in the encoder (a LiDAR
  token within its ``num_layers``-hop kNN neighbourhood, Eq. 3) and the share of LiDAR tokens
  within 3 m of the target's true path.
* ``context_use(model, scenarios)``: all of it over the scenes' targets, by type and on the
  LiDAR subsets (``mgtr_ref.ablation.subsets``), and the official metrics with each kind
  removed. ``benchmarks/context_use.py`` prints it for a checkpoint.

Taught in notebook 08 (``notebooks/08_intention_goals_decoder.ipynb``).

Deviations from the paper: none (the paper reports no such measurements).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from mgtr_ref.ablation.subsets import SUBSETS, subset_tracks
from mgtr_ref.inputs.sample import Batch, collate, scene_samples
from mgtr_ref.inputs.agent_polylines import FUTURE_POSITION, VELOCITY
from mgtr_ref.model.decoder import MEAN, DecoderOutput
from mgtr_ref.model.local_attention import allowed_from_knn, knn
from mgtr_ref.model.losses import assign_modes, final_valid_positions
from mgtr_ref.model.mgtr import MGTR
from mgtr_ref.scenario import ObjectType

KINDS = ("agents", "map", "lidar")
TYPES = {"vehicle": ObjectType.VEHICLE, "pedestrian": ObjectType.PEDESTRIAN,
         "cyclist": ObjectType.CYCLIST}


def without(batch: Batch, kind: str) -> Batch:
    """``batch`` with every token of ``kind`` (``KINDS``) removed; the target always stays."""
    if kind == "agents":
        token, points = batch.agent_token_mask.clone(), batch.agent_mask.clone()
        token[:, 1:], points[:, 1:] = False, False                     # (B, A), (B, A, T_h)
        return replace(batch, agent_token_mask=token, agent_mask=points)
    if kind == "map":
        return replace(batch, map_token_mask=torch.zeros_like(batch.map_token_mask),
                       map_point_mask=torch.zeros_like(batch.map_point_mask))
    if kind == "lidar":
        return replace(batch, lidar_token_mask=torch.zeros_like(batch.lidar_token_mask))
    raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")


@torch.no_grad()
def prediction_change(model: MGTR, batch: Batch, kind: str,
                      full: DecoderOutput | None = None) -> dict[str, np.ndarray]:
    """(B,) endpoint displacement (m) and mode-probability total variation (module docstring);
    ``full``: the decoder's output on ``batch`` if the caller has it."""
    if full is None:
        _, full = model(batch)
    _, cut = model(without(batch, kind))
    p, q = full.logits[-1].softmax(-1), cut.logits[-1].softmax(-1)         # (B, K)
    ends = [d.trajectories[-1][..., -1, MEAN] for d in (full, cut)]       # (B, K, 2) each
    move = torch.linalg.norm(ends[0] - ends[1], dim=-1)                   # (B, K)
    return {"endpoint_m": (p * move).sum(-1).numpy(),
            "probability_tv": (0.5 * (p - q).abs().sum(-1)).numpy()}


PATH_NEAR = 3.0  # m: a LiDAR token "along the path" lies this near a true future position


@torch.no_grad()
def token_reach(model: MGTR, batch: Batch) -> dict[str, np.ndarray]:
    """Per sample (B,), in metres unless said: ``map_reach_m`` and ``lidar_reach_m``, the
    farthest map / LiDAR token from the search centre; ``nearest_map_m``, the map token
    nearest the target; ``lidar_to_target`` (bool), a LiDAR token within the target token's
    ``num_layers``-hop kNN neighbourhood; ``lidar_along_path``, the share of LiDAR tokens
    within ``PATH_NEAR`` of the target's valid true future (NaN where there are none, and for
    a model that reads no LiDAR)."""
    enc = model.encoder
    x, positions, mask = enc.tokens(batch)                                 # (B, N, .)
    index, valid = knn(positions, mask, enc.config.num_neighbors, enc.config.attention_chunk)
    allowed = allowed_from_knn(index, valid, x.shape[1]).float()          # (B, N, N) j in κ(i)
    reached = torch.zeros_like(mask)                                       # (B, N)
    reached[:, 0] = True                                                   # the target's token
    for _ in range(len(enc.layers)):           # what reaches the target within L layers
        reached = reached | (torch.bmm(reached.float()[:, None], allowed)[:, 0] > 0)
    a, m = batch.agent_features.shape[1], batch.map_points.shape[1]
    velocity = batch.agent_features[:, 0, -1, VELOCITY]

    def farthest(xy, ok, kind):                                            # (B,), NaN if none
        if not ok.shape[-1]:
            return torch.full(ok.shape[:1], torch.nan)
        centre = model.decoder.search_centre(velocity, kind)               # (B, 2)
        d = torch.linalg.norm(xy[..., :2] - centre[:, None], dim=-1)
        return torch.where(ok.any(-1), d.masked_fill(~ok, -1).amax(-1), torch.nan)

    map_xy, map_ok = batch.map_positions[..., :2], batch.map_token_mask
    lidar_xy, lidar_ok = batch.lidar_positions[..., :2], batch.lidar_token_mask
    if not enc.config.use_lidar:                          # a row that reads no LiDAR tokens
        lidar_xy, lidar_ok = lidar_xy[:, :0], lidar_ok[:, :0]
    near = torch.linalg.norm(map_xy, dim=-1).masked_fill(~map_ok, torch.inf).amin(-1)  # (B,)
    future = batch.agent_future[:, 0, :, FUTURE_POSITION]                  # (B, T, 2)
    path_ok = batch.agent_future_mask[:, 0]                                # (B, T)
    if lidar_ok.shape[-1]:
        to_path = torch.cdist(lidar_xy, future).masked_fill(~path_ok[:, None],
                                                            torch.inf).amin(-1)  # (B, L)
        along = ((to_path <= PATH_NEAR) & lidar_ok).sum(-1) / lidar_ok.sum(-1)  # NaN if none
    else:
        along = torch.full(lidar_ok.shape[:1], torch.nan)
    lidar_tokens = torch.zeros_like(mask)                                  # (B, N)
    lidar_tokens[:, a + m:] = mask[:, a + m:]    # empty unless the encoder reads LiDAR
    return {"map_reach_m": farthest(map_xy, map_ok, "map").numpy(),
            "lidar_reach_m": farthest(lidar_xy, lidar_ok, "lidar").numpy(),
            "nearest_map_m": torch.where(map_ok.any(-1), near, torch.nan).numpy(),
            "lidar_to_target": (reached & lidar_tokens).any(-1).numpy(),
            "lidar_along_path": along.numpy()}


@torch.no_grad()
def _layer_moves(model: MGTR, batch: Batch,
                 dec: DecoderOutput | None = None) -> list[dict[str, np.ndarray]]:
    """Per decoder layer, per mode (B·K,) or per sample (B,), the distances (m) that
    ``layer_refinement`` takes the medians of (``dec``: the decoder's output, if known)."""
    if dec is None:
        _, dec = model(batch)
    goals = model.decoder.goals_for(batch.agent_types[:, 0])              # (B, K, 2)
    future, mask = batch.agent_future[:, 0], batch.agent_future_mask[:, 0]
    truth = final_valid_positions(future, mask)                           # (B, 2)
    mode = assign_modes("nearest_goal", goals, None, future, mask)        # (B,) learning mode
    rows, has = torch.arange(len(mode)), mask.any(-1)                     # (B,), (B,)
    out = []
    for trajectory, start in zip(dec.trajectories, dec.query_positions, strict=True):
        end = trajectory[..., -1, MEAN]                                   # (B, K, 2)
        out.append({"from_query_m": torch.linalg.norm(end - start, dim=-1).flatten(),
                    "from_goal_m": torch.linalg.norm(end - goals, dim=-1).flatten(),
                    "learning_mode_error_m": torch.linalg.norm(end[rows, mode] - truth,
                                                               dim=-1)[has],
                    "goal_error_m": torch.linalg.norm(goals[rows, mode] - truth, dim=-1)[has]})
    return [{k: v.numpy() for k, v in layer.items()} for layer in out]


def layer_refinement(model: MGTR, batch: Batch) -> list[dict[str, float]]:
    """Per decoder layer, the medians (m) of the module docstring: the modes' endpoints from
    their query position and from their goal, the learning mode's endpoint error and its bare
    goal's."""
    return [{k: float(np.median(v)) for k, v in layer.items()}
            for layer in _layer_moves(model, batch)]


@torch.no_grad()
def loss_shares(model: MGTR, batch: Batch) -> dict[str, dict[str, float]]:
    """{term: {"weighted": w · L, "share": |w · L| / Σ |w · L|}} of the training loss."""
    parts = model.loss(batch)
    cfg = model.config.loss
    weights = {"aux": cfg.aux_weight, "gmm": cfg.gmm_weight, "velocity": cfg.velocity_weight,
               "cls": cfg.cls_weight}
    if cfg.position_weight:                     # the optional σ-free position term
        weights["position"] = cfg.position_weight
    weighted = {name: float(parts[name]) * w for name, w in weights.items()}
    total = sum(abs(v) for v in weighted.values()) or 1.0
    return {name: {"weighted": v, "share": abs(v) / total} for name, v in weighted.items()}


def _groups(batch: Batch, subsets: dict) -> dict[str, np.ndarray]:
    """{"all", each type, each LiDAR subset: (B,) bool} of the batch's samples."""
    types = batch.agent_types[:, 0].numpy()
    keys = zip(batch.scenario_id, batch.track_index.tolist(), strict=True)
    member = [subsets.get(key, ()) for key in keys]
    out = {"all": np.ones(len(types), bool),
           **{name: types == int(t) for name, t in TYPES.items()}}
    for name in SUBSETS:
        out[name] = np.array([name in m for m in member], bool)
    return out


def _metrics(scenarios, predictions) -> dict[str, dict[str, float]]:
    """{metric: {"average", each type: value}} of the official metrics (NaN: no agents)."""
    from mgtr_ref.metrics.evaluate import evaluate_predictions

    metrics = evaluate_predictions(scenarios, predictions)
    return {m: {"average": metrics.average(m),
                **dict(zip(TYPES, map(float, metrics.per_type(m)), strict=True))}
            for m in ("minFDE", "MissRate", "mAP")}


def context_use(model: MGTR, scenarios, batch_size: int = 16) -> dict:
    """The module docstring's measurements over every target of ``scenarios``: mean
    prediction change per kind removed and group, the layers' medians, the loss shares
    (mean over batches) and the official metrics with each kind removed."""
    from mgtr_ref.training.predict import predict_samples

    model.eval()
    cfg = model.config
    kinds = [k for k in KINDS if k != "lidar" or cfg.encoder.use_lidar]
    samples = [s for scenario in scenarios for s in scene_samples(scenario, cfg.inputs)]
    subsets = {}
    for scenario in scenarios:
        for name, tracks in subset_tracks(scenario).items():
            for t in tracks:
                subsets.setdefault((scenario.scenario_id, t), set()).add(name)
    change = {k: {"endpoint_m": [], "probability_tv": []} for k in kinds}
    groups, layers, losses = [], [], []
    for i in range(0, len(samples), batch_size):
        batch = collate(samples[i: i + batch_size], cfg.inputs)
        groups.append(_groups(batch, subsets))
        with torch.no_grad():
            _, full = model(batch)                # the unchanged batch, once for all figures
        for kind in kinds:
            for name, value in prediction_change(model, batch, kind, full).items():
                change[kind][name].append(value)
        layers.append(_layer_moves(model, batch, full))
        losses.append(loss_shares(model, batch))
    member = {g: np.concatenate([b[g] for b in groups]) for g in groups[0]}
    masking = {kind: {g: {name: (float(np.concatenate(v)[chosen].mean()) if chosen.any()
                                 else None) for name, v in by.items()}
                      for g, chosen in member.items()}
               for kind, by in change.items()}
    refinement = [{k: float(np.median(np.concatenate([b[j][k] for b in layers])))
                   for k in layers[0][j]} for j in range(len(layers[0]))]
    shares = {term: {k: float(np.mean([b[term][k] for b in losses])) for k in ("weighted",
                                                                              "share")}
              for term in losses[0]}
    metrics = {"full": _metrics(scenarios, predict_samples(model, samples, batch_size))}
    for kind in kinds:
        cut = predict_samples(model, samples, batch_size,
                              transform=lambda b, kind=kind: without(b, kind))
        metrics[f"without {kind}"] = _metrics(scenarios, cut)
    return {"samples": len(samples), "groups": {g: int(c.sum()) for g, c in member.items()},
            "masking": masking, "layers": refinement, "loss": shares, "metrics": metrics}
