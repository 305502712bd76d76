"""MGTR in one page: the whole model of the ``tiny`` preset, top to bottom, in torch and NumPy.

This file stands alone: it imports torch, NumPy and the standard library, nothing of
``mgtr_ref``, so it can be copied anywhere and read in one sitting. It starts where the
package's preprocessing ends, from padded arrays (agent histories, map polylines and LiDAR
voxels around each agent to predict, in that agent's frame), and goes through the model of
the paper (Sec. III): tokens (Eqs. 1-2), the local-attention encoder (Eq. 3), future state
enhancement (Eq. 4), the intention-query decoder with its context search (Eqs. 5-8), the
losses (Sec. III-D) and NMS (Sec. IV-B). The package computes the same function, with faster
paths and many more checks; ``tests/test_one_page.py`` loads the package's weights into this
model and asserts the same predictions, loss and gradients.

    python -m mgtr_ref.one_page            # train on the sample town's 35 targets

On 2 cores it fits 34 of the 35 within 1 m at 8 s (best of 6) in about 3 minutes.

The input file, ``data_samples/town/one_page_inputs.npz``, is the sample town's 16 scenes as
``mgtr_ref.course.one_page_inputs()`` writes them (the package's ``collate`` of its samples,
plus K-means intention goals). Shape letters: ``B`` agents to predict (samples), ``A`` agents,
``T_h`` = 11 history steps, ``T`` = 80 future steps, ``M`` map tokens, ``S`` points per map
polyline, ``L`` LiDAR tokens, ``N = A + M + L`` tokens, ``C`` channels, ``K`` intention goals.

Deviations from the paper: the package's, written in ``book/deviations.md`` (MTR's sizes and
losses where the paper is silent, LayerNorm for BatchNorm, the kinematic anchor of the means).
"""
from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

INPUTS = Path(__file__).resolve().parents[1] / "data_samples" / "town" / "one_page_inputs.npz"


@dataclass(frozen=True)
class Config:
    """The ``tiny`` preset (the paper's values are in comments)."""

    d: int = 32                   # C, token width (paper/MTR: 256)
    heads: int = 4                # attention heads (MTR: 8)
    encoder_layers: int = 2       # local-attention layers (paper: 6)
    neighbours: int = 8           # k of kappa, Eq. 3 (paper: 32)
    ffn: int = 64                 # FFN width of encoder and decoder (MTR: 1024)
    agent_hidden: int = 32        # agent polyline encoder width (MTR: 256), 1 pre-layer
    map_hidden: int = 16          # map polyline encoder width (MTR: 64), 3 pre-layers
    lidar_hidden: int = 32        # LiDAR token MLP width (ours)
    future_hidden: int = 32       # future-state MLP width (MTR: 512)
    map_granularities: int = 2    # 10- and 20-point polylines (Sec. IV-B)
    lidar_granularities: int = 2  # 0.8 m and 1.6 m voxels (Sec. IV-B)
    goals: int = 8                # K intention goals per type (paper: 64)
    decoder_layers: int = 2       # (paper: 6)
    motion_map: int = 24          # |theta| map tokens near tau v (MTR: 256)
    trajectory_map: int = 12      # |eta| map tokens near each query's path (MTR: 128)
    motion_lidar: int = 12        # |theta| LiDAR tokens (ours)
    trajectory_lidar: int = 6     # |eta| LiDAR tokens (ours)
    search_horizon: float = 4.0   # tau, s: the motion-aware centre tau v (ours)
    stride: int = 10              # eta uses every 10th waypoint (1 s)
    steps: int = 80               # T, 8 s at 10 Hz
    modes: int = 6                # trajectories kept by NMS
    nms_distance: float = 2.5     # m, every type (MTR)
    velocity_weight: float = 0.5  # of L_vel (MTR)
    learning_rate: float = 3e-3   # AdamW, full batch
    weight_decay: float = 0.01
    epochs: int = 1500            # one step each: the whole town is one batch
    decay_start: int = 1200       # the rate halves every decay_every epochs after this
    decay_every: int = 75
    grad_clip: float = 10.0


AGENT_FEATURES, MAP_FEATURES, LIDAR_FEATURES = 30, 31, 57   # C_a, C_m, C_v of the inputs
VELOCITY = slice(8, 10)           # the agent features' vx, vy (agent frame)
PEDESTRIAN, CYCLIST = 2, 3        # WOMD object types (vehicle 1; others use the vehicle row)


# ---- building blocks ---------------------------------------------------------------------------
def mlp(sizes, final_activation=True) -> nn.Sequential:
    """Linear -> LayerNorm -> ReLU per layer, the last Linear plain unless asked."""
    layers = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or final_activation:
            layers += [nn.LayerNorm(b), nn.ReLU()]
    return nn.Sequential(*layers)


def masked_max(x, mask):
    """Max over the valid points: (..., S, C), (..., S) -> (..., C); 0 where none is valid."""
    pooled = x.masked_fill(~mask[..., None], float("-inf")).max(-2).values
    return torch.where(mask.any(-1, keepdim=True), pooled, torch.zeros_like(pooled))


def sine_encoding(xy, d):
    """PE of Eq. 3 (MTR's): (..., 2) metres -> (..., d), sin/cos of y then of x."""
    half = d // 2
    j = torch.arange(half, dtype=torch.float32)
    freq = 10000.0 ** (2 * torch.div(j, 2, rounding_mode="floor") / half)       # (d/2,)
    angles = xy[..., None].float() * 2 * math.pi / freq                         # (..., 2, d/2)
    # (..., 2, d/2)
    enc = torch.stack([angles[..., 0::2].sin(), angles[..., 1::2].cos()], -1).flatten(-2)
    return torch.cat([enc[..., 1, :], enc[..., 0, :]], -1)


def distances(a, b):
    """(B, P, D), (B, Q, D) -> (B, P, Q), each distance computed directly (exact ties)."""
    return torch.cdist(a, b, compute_mode="donot_use_mm_for_euclid_dist")


def nearest(d, count):
    """Membership (..., Q) bool of the ``count`` smallest finite d (..., Q), ties to the
    lower index (a stable sort): kappa, theta and eta all pick tokens this way."""
    order = d.sort(dim=-1, stable=True).indices[..., :count]                   # (..., count)
    finite = torch.isfinite(d.gather(-1, order))                                 # (..., count)
    return torch.zeros_like(d, dtype=torch.bool).scatter(-1, order, finite)


def attend(q, k, v, allowed, heads):
    """Multi-head attention over allowed keys: q (B, P, C), k, v (B, Q, C), allowed
    (B, P, Q) -> (B, P, C); a query with no allowed key gets 0."""
    q, k, v = (x.unflatten(-1, (heads, -1)).transpose(1, 2) for x in (q, k, v))  # (B,h,X,C/h)
    scores = q @ k.transpose(-1, -2) / math.sqrt(q.shape[-1])                  # (B, h, P, Q)
    weights = scores.masked_fill(~allowed[:, None], float("-inf")).softmax(-1).nan_to_num(0.0)
    return (weights @ v).transpose(1, 2).flatten(-2)                          # (B, P, C)


class PolylineEncoder(nn.Module):
    """Eq. 1: F = phi(MLP(Gamma(P))), a PointNet over each polyline's valid points."""

    def __init__(self, c_in, hidden, c_out, pre_layers=1):
        super().__init__()
        self.pre = mlp([c_in] + [hidden] * pre_layers)
        self.post = mlp([2 * hidden, hidden, hidden])
        self.out = mlp([hidden, hidden, c_out], final_activation=False)

    def forward(self, points, mask):                       # (..., S, C_in), (..., S) bool
        x = self.pre(points)                                                    # (..., S, h)
        x = torch.cat([x, masked_max(x, mask)[..., None, :].expand_as(x)], -1)  # (..., S, 2h)
        token = self.out(masked_max(self.post(x), mask))                        # (..., C)
        return token * mask.any(-1, keepdim=True)          # an empty polyline gives 0


def by_granularity(encoders, x, granularity, mask, *extra):
    """Each token through the encoder of its granularity (weights not shared): (B, X, C)."""
    out = 0
    for g, encoder in enumerate(encoders):
        out = out + encoder(x, *extra) * (mask & (granularity == g))[..., None]
    return out


# ---- the encoder (Sec. III-A, III-B) -----------------------------------------------------------
class LocalAttentionLayer(nn.Module):
    """Eq. 3: each token attends to its k nearest tokens, Q = K = F + PE, V = F; post-norm."""

    def __init__(self, c: Config):
        super().__init__()
        self.q, self.k, self.v, self.o = (nn.Linear(c.d, c.d) for _ in range(4))
        self.ffn = nn.Sequential(nn.Linear(c.d, c.ffn), nn.ReLU(), nn.Dropout(0.0),
                                 nn.Linear(c.ffn, c.d))
        self.norm1, self.norm2, self.heads = nn.LayerNorm(c.d), nn.LayerNorm(c.d), c.heads

    def forward(self, x, pe, allowed, mask):               # (B, N, C), (B, N, C), (B, N, N)
        attended = attend(self.q(x + pe), self.k(x + pe), self.v(x), allowed, self.heads)
        x = self.norm1(x + self.o(attended))
        return self.norm2(x + self.ffn(x)) * mask[..., None]   # padded tokens stay 0


class FutureState(nn.Module):
    """Eq. 4: every agent's 8 s future (x, y, vx, vy) from its token, encoded and fused back."""

    def __init__(self, c: Config):
        super().__init__()
        self.steps = c.steps
        self.head = mlp([c.d, c.future_hidden, c.future_hidden, c.steps * 4], False)
        self.encode = PolylineEncoder(5, c.future_hidden, c.d)
        self.fuse = mlp([2 * c.d, c.future_hidden, c.d], final_activation=False)

    def forward(self, tokens, positions, mask):            # (B, A, C), (B, A, 3), (B, A)
        b, a, _ = tokens.shape
        future = self.head(tokens).view(b, a, self.steps, 4)            # offsets (B, A, T, 4)
        # (B,A,T,4)
        future = torch.cat([future[..., :2] + positions[..., None, :2], future[..., 2:]], -1)
        # (B, A, T, 1)
        t = torch.linspace(1 / self.steps, 1.0, self.steps).expand(b, a, -1)[..., None]
        encoded = self.encode(torch.cat([future, t], -1), mask[..., None].expand(-1, -1,
                                                                               self.steps))
        return self.fuse(torch.cat([tokens, encoded], -1)) * mask[..., None], future


class Encoder(nn.Module):
    """Tokens of agents, map and LiDAR (Eqs. 1-2), local attention (Eq. 3), futures (Eq. 4)."""

    def __init__(self, c: Config):
        super().__init__()
        self.c = c
        self.agent_encoder = PolylineEncoder(AGENT_FEATURES, c.agent_hidden, c.d)
        self.map_encoders = nn.ModuleList(PolylineEncoder(MAP_FEATURES, c.map_hidden, c.d, 3)
                                          for _ in range(c.map_granularities))
        self.lidar_mlps = nn.ModuleList(mlp([LIDAR_FEATURES, c.lidar_hidden, c.d], False)
                                        for _ in range(c.lidar_granularities))
        self.layers = nn.ModuleList(LocalAttentionLayer(c) for _ in range(c.encoder_layers))
        self.future = FutureState(c)

    def forward(self, b):
        f_a = self.agent_encoder(b["agent_features"], b["agent_mask"])              # (B, A, C)
        f_a = f_a * b["agent_token_mask"][..., None]
        f_m = by_granularity(self.map_encoders, b["map_points"], b["map_granularity"],
                             b["map_token_mask"], b["map_point_mask"])              # (B, M, C)
        f_l = by_granularity(self.lidar_mlps, b["lidar_features"], b["lidar_granularity"],
                             b["lidar_token_mask"])                                 # (B, L, C)
        x = torch.cat([f_a, f_m, f_l], 1)                                           # (B, N, C)
        # (B,N,3)
        pos = torch.cat([b["agent_positions"], b["map_positions"], b["lidar_positions"]], 1)
        # (B,N)
        mask = torch.cat([b["agent_token_mask"], b["map_token_mask"], b["lidar_token_mask"]], 1)
        # kappa of Eq. 3, once for all layers: the k nearest valid tokens (3-D), itself included
        d = distances(pos, pos).masked_fill(~mask[:, None], float("inf"))          # (B, N, N)
        allowed = nearest(d, min(self.c.neighbours, x.shape[1])) & mask[..., None]
        pe = sine_encoding(pos[..., :2], self.c.d)                                  # (B, N, C)
        for layer in self.layers:
            x = layer(x, pe, allowed, mask)
        a = f_a.shape[1]
        agents, future = self.future(x[:, :a], b["agent_positions"], b["agent_token_mask"])
        return dict(tokens=x, positions=pos, mask=mask, agents=agents, future=future, a=a,
                    m=f_m.shape[1])


# ---- the decoder (Sec. III-C) ------------------------------------------------------------------
class DecoderLayer(nn.Module):
    """Self-attention among the K queries (Eq. 5; none in layer 1, whose content is 0),
    cross-attention to the context gamma (Eq. 6), fusion with the target's token."""

    def __init__(self, c: Config, first: bool):
        super().__init__()
        self.self_attn = None if first else nn.MultiheadAttention(c.d, c.heads, batch_first=True)
        self.cross_q, self.cross_k, self.cross_v, self.cross_o = (nn.Linear(c.d, c.d)
                                                                  for _ in range(4))
        self.fuse = mlp([2 * c.d, c.ffn, c.d], final_activation=False)
        self.norms = nn.ModuleList(nn.Identity() if first and i == 0 else nn.LayerNorm(c.d)
                                   for i in range(3))
        self.heads = c.heads

    def forward(self, content, pe, context, keys, target):   # (B, K, C), .., (B, N, C), (B, K, N)
        if self.self_attn is not None:                                               # Eq. 5
            attended = self.self_attn(content + pe, content + pe, content, need_weights=False)[0]
            content = self.norms[0](content + attended)
        cross = attend(self.cross_q(content + pe), self.cross_k(context),
                       self.cross_v(context), keys, self.heads)                       # Eq. 6
        f_c = self.norms[1](content + self.cross_o(cross))
        return self.norms[2](f_c + self.fuse(torch.cat([f_c, target[:, None].expand_as(f_c)],
                                                       -1)))


def type_row(types):
    """WOMD object type (B,) -> row of the per-type goal table: vehicle 0, pedestrian 1,
    cyclist 2 (other types use the vehicle row)."""
    return (types == PEDESTRIAN).long() + 2 * (types == CYCLIST).long()


def near(xy, mask, points, count):
    """The ``count`` valid tokens xy (B, X, 2) nearest to any of points (B, P, W, 2), as a
    (B, P, X) membership mask: theta and eta of Eq. 7."""
    d = distances(points.flatten(1, 2), xy).unflatten(1, points.shape[1:3]).amin(2)  # (B,P,X)
    return nearest(d.masked_fill(~mask[:, None], float("inf")), min(count, xy.shape[1]))


class Decoder(nn.Module):
    """K intention queries per target, refined layer by layer, a GMM head on each layer."""

    def __init__(self, c: Config, goals):
        super().__init__()
        self.c = c
        self.register_buffer("goals", torch.as_tensor(goals, dtype=torch.float32))  # (3, K, 2)
        self.query_pe = mlp([c.d, c.d, c.d], final_activation=False)
        self.layers = nn.ModuleList(DecoderLayer(c, i == 0) for i in range(c.decoder_layers))
        self.cls_heads = nn.ModuleList(mlp([c.d, c.d, 1], False) for _ in self.layers)
        for head in self.cls_heads:       # a bias shared by the K logits cancels in the softmax
            head[-1] = nn.Linear(c.d, 1, bias=False)
        self.reg_heads = nn.ModuleList(mlp([c.d, c.d, c.steps * 7], False) for _ in self.layers)

    def keys(self, enc, centre, path):
        """gamma of Eq. 7 as a (B, K, N) mask: every agent, and per kind (map, LiDAR) the
        union of theta (nearest to the centre tau v) and eta (nearest to each query's path)."""
        c, a, m = self.c, enc["a"], enc["m"]
        xy, mask = enc["positions"][..., :2], enc["mask"]                 # (B, N, 2), (B, N)
        b, k = path.shape[:2]
        parts = [mask[:, None, :a].expand(b, k, a)]
        for kind, n_theta, n_eta in ((slice(a, a + m), c.motion_map, c.trajectory_map),
                                     (slice(a + m, None), c.motion_lidar, c.trajectory_lidar)):
            theta = near(xy[:, kind], mask[:, kind], centre[:, None, None], n_theta)  # (B, 1, X)
            eta = near(xy[:, kind], mask[:, kind], path, n_eta)                      # (B, K, X)
            parts.append(theta | eta)                                                # Eq. 7
        return torch.cat(parts, -1)

    def forward(self, enc, types, velocity):                 # (B,) types, (B, 2) velocity
        c = self.c
        tokens = torch.cat([enc["agents"], enc["tokens"][:, enc["a"]:]], 1)          # F_e
        context = tokens + sine_encoding(enc["positions"][..., :2], c.d)             # + PE
        centre = c.search_horizon * velocity                 # motion-aware: tau v (B, 2)
        position = self.goals[type_row(types)]               # each query starts at its goal
        # (B,K,1,2), (B,K,C)
        path, content = position[:, :, None], torch.zeros(*position.shape[:2], c.d)
        s = torch.arange(1, c.steps + 1)[:, None] / c.steps                          # (T, 1)
        logits, trajectories = [], []
        for layer, cls, reg in zip(self.layers, self.cls_heads, self.reg_heads, strict=True):
            pe = self.query_pe(sine_encoding(position, c.d))                         # (B, K, C)
            content = layer(content, pe, context, self.keys(enc, centre, path),
                            enc["agents"][:, 0])
            gmm = reg(content).view(*content.shape[:2], c.steps, 7)   # mu, log sigma, rho, v
            # the kinematic anchor: leaves with the current velocity, ends at the query position
            anchor = (s ** 2 * position[:, :, None]
                      + (c.steps * 0.1 * s * (1 - s)) * velocity[:, None, None])    # (B,K,T,2)
            gmm = torch.cat([gmm[..., :2] + anchor, gmm[..., 2:]], -1)  # mu_t = a_t + d mu_t
            logits.append(cls(content)[..., 0])                                    # (B, K)
            trajectories.append(gmm)                                               # (B,K,T,7)
            path = gmm[:, :, c.stride - 1::c.stride, :2].detach()     # next layer's eta path
            position = gmm[:, :, -1, :2].detach()                     # and query position
        return logits, trajectories


class MGTR(nn.Module):
    def __init__(self, c: Config, goals):
        super().__init__()
        self.encoder, self.decoder = Encoder(c), Decoder(c, goals)

    def forward(self, b):
        enc = self.encoder(b)
        velocity = b["agent_features"][:, 0, -1, VELOCITY]      # the target's, in its frame
        return enc, *self.decoder(enc, b["agent_types"][:, 0], velocity)


# ---- losses (Sec. III-D) -----------------------------------------------------------------------
def gmm_nll(p, y, mask):
    """-log N(y | mu, Sigma) of a bivariate Gaussian, summed over valid steps; log sigma and
    rho clipped as MTR: p (B, T, 7), y (B, T, 2), mask (B, T) -> (B,)."""
    log_sx, log_sy = p[..., 2:4].clamp(-1.609, 5.0).unbind(-1)
    rho = p[..., 4].clamp(-0.5, 0.5)
    dx, dy = ((y - p[..., :2]) / torch.stack([log_sx, log_sy], -1).exp()).unbind(-1)
    nll = (math.log(2 * math.pi) + log_sx + log_sy + 0.5 * torch.log(1 - rho ** 2)
           + 0.5 / (1 - rho ** 2) * (dx ** 2 + dy ** 2 - 2 * rho * dx * dy))
    return (nll * mask).sum(-1)


def loss(model, b, c: Config):
    """L_aux + mean over layers of (L_GMM + 0.5 L_vel + L_cls): the mode that learns each
    target is the one whose intention goal lies nearest its true endpoint (hard assignment)."""
    enc, logits, trajectories = model(b)
    future, mask = b["agent_future"][:, 0], b["agent_future_mask"][:, 0].float()   # (B, T, 4)
    has = (mask.sum(1) > 0).float()
    last = torch.where(mask.bool(), torch.arange(c.steps), -1).amax(1).clamp(min=0)   # (B,)
    end = future[torch.arange(len(last)), last, :2]                  # last true position (B, 2)
    goals = model.decoder.goals[type_row(b["agent_types"][:, 0])]                  # (B, K, 2)
    mode = torch.linalg.norm(goals - end[:, None], dim=-1).argmin(1)               # (B,)
    total = 0.0
    for p, traj in zip(logits, trajectories, strict=True):
        chosen = traj[torch.arange(len(mode)), mode]                               # (B, T, 7)
        vel = ((chosen[..., 5:7] - future[..., 2:4]).abs().sum(-1) * mask).sum(-1)
        cls = nn.functional.cross_entropy(p, mode, reduction="none")
        per_sample = gmm_nll(chosen, future[..., :2], mask) + c.velocity_weight * vel + cls
        total = total + (per_sample * has).sum() / has.sum().clamp(min=1) / len(logits)
    # L_aux: L1 of every agent's predicted future, summed over steps, averaged over agents
    valid = (b["agent_future_mask"] & b["agent_token_mask"][..., None]).float()    # (B, A, T)
    per_agent = ((enc["future"] - b["agent_future"]).abs().sum(-1) * valid).sum(-1)
    agents = (valid.sum(-1) > 0).float()
    per_target = (per_agent * agents).sum(1) / agents.sum(1).clamp(min=1)
    some = (agents.sum(1) > 0).float()
    return total + (per_target * some).sum() / some.sum().clamp(min=1)


# ---- inference (Sec. IV-B) ---------------------------------------------------------------------
@torch.no_grad()
def predict(model, b, c: Config):
    """6 trajectories (B, 6, T, 2) in each target's frame and their probabilities (B, 6):
    greedy NMS on the last layer's endpoints, then the probabilities renormalised."""
    _, logits, trajectories = model(b)
    probs, ends = logits[-1].softmax(-1), trajectories[-1][:, :, -1, :2]            # (B, K)
    rows = torch.arange(len(probs))
    alive = torch.ones_like(probs, dtype=torch.bool)                                 # (B, K)
    taken = torch.zeros_like(alive)
    picks = []
    for _ in range(c.modes):             # the most probable candidate not yet suppressed ...
        free = probs.masked_fill(~alive | taken, -1.0)
        best = torch.where(free.amax(1) >= 0, free.argmax(1),
                           probs.masked_fill(taken, -1.0).argmax(1))  # ... or suppressed one
        picks.append(best)
        taken[rows, best] = True
        alive &= distances(ends, ends)[rows, best] > c.nms_distance
    picks = torch.stack(picks, 1)                                                   # (B, 6)
    chosen = probs[rows[:, None], picks]
    return trajectories[-1][rows[:, None], picks, :, :2], chosen / chosen.sum(1, keepdim=True)


# ---- training on the sample town ---------------------------------------------------------------
def load_inputs(path=INPUTS):
    """The arrays of ``one_page_inputs.npz`` as tensors, and the (3, K, 2) goals."""
    with np.load(path) as f:
        arrays = {k: torch.from_numpy(f[k]) for k in f.files if k not in ("goals", "scenario_id")}
        return arrays, f["goals"]


def learning_rate(c: Config, epoch: int) -> float:
    """AdamW's rate: halved every ``decay_every`` epochs after ``decay_start`` (Sec. IV-B)."""
    return c.learning_rate * 0.5 ** (max(0, epoch - c.decay_start) // c.decay_every)


def train(b, goals, c: Config = Config(), epochs=None, seed=0, say=print):
    """Full-batch AdamW with gradient clipping; returns the trained model."""
    torch.manual_seed(seed)
    model = MGTR(c, goals)
    opt = torch.optim.AdamW(model.parameters(), lr=c.learning_rate, weight_decay=c.weight_decay)
    epochs = c.epochs if epochs is None else epochs
    for epoch in range(epochs):
        for group in opt.param_groups:
            group["lr"] = learning_rate(c, epoch)
        value = loss(model, b, c)
        opt.zero_grad()
        value.backward()
        nn.utils.clip_grad_norm_(model.parameters(), c.grad_clip)
        opt.step()
        if epoch % 100 == 0 or epoch == epochs - 1:
            say(f"epoch {epoch:4d}  loss {value.item():9.2f}")
    return model


def fitted(model, b, c: Config) -> np.ndarray:
    """Best-of-6 distance (m) of each target's predicted 8 s position from the truth."""
    xy, _ = predict(model, b, c)
    truth = b["agent_future"][:, 0, -1, :2]                                         # (B, 2)
    return torch.linalg.norm(xy[:, :, -1] - truth[:, None], dim=-1).amin(1).numpy()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Train MGTR in one page on the sample town.")
    parser.add_argument("--inputs", default=str(INPUTS))
    parser.add_argument("--epochs", type=int, default=Config.epochs)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(2)
    b, goals = load_inputs(args.inputs)
    start = time.time()
    model = train(b, goals, Config(), args.epochs, args.seed)
    errors = fitted(model, b, Config())
    print(f"{int((errors <= 1.0).sum())} of {len(errors)} targets end within 1 m of their true "
          f"8 s position (best of 6); {time.time() - start:.0f} s")


if __name__ == "__main__":
    main()
