"""The MGTR decoder (paper Sec. III-C): intention queries, context search γ = η ∪ θ, GMM heads.

For each agent of interest there are ``K`` intention queries, one per intention goal of its
type. Query content starts at zero, ``F_d^0 = 0``; its position is the goal at the first layer
and, afterwards, the endpoint predicted for that mode by the previous layer. Each of the
``num_layers`` layers does:

1. **Self-attention among the K queries** (Eq. 5): ``Q = K = F_d + PE, V = F_d``.
2. **Cross-attention to context** (Eq. 6): ``Q = F_I + PE``, ``K = V = γ(F_e) + PE(γ(F_e))``
   over the encoder's tokens. The keys of each query (``context_keys``) are a set, kept as a
   boolean mask over the ``N`` encoder tokens, so that no token can be counted twice:

   * **every agent token** (future-aware, the target's own included), as MTR's decoder
     attends to all agents;
   * for map tokens and, separately, for LiDAR tokens, the union (Eq. 7) of
     ``θ``, the motion-aware search: the ``num_motion_*_tokens`` tokens of that kind nearest to
     the agent's search centre ``τ v`` (its frame), shared by all queries, and
     ``η``, the trajectory-aware search: for each query the ``num_trajectory_*_tokens``
     tokens of that kind nearest to the trajectory this mode predicted at the previous layer
     (the goal, at layer 1).

   Each kind has its own budget, so adding LiDAR tokens adds context instead of pushing map
   and agent tokens out of a shared one.
3. A feed-forward fusion of the query with the target agent's token (as MTR), post-norm.
4. **GMM heads** (Eq. 8): ``p = MLP(F_d) ∈ R^K`` and ``T_target ∈ R^{K×T×7}``:
   ``μx, μy, log σx, log σy, ρ, vx, vy`` per step, in the agent's frame. The means are
   **anchored**, ``μ_t = a_t + Δμ_t`` with ``Δμ = MLP(F_d)``, so that the head learns a
   residual of metres, not the 40 m of a long path (see deviations). ``DecoderConfig.anchor``:

   * ``"kinematic"`` (the default): the quadratic path that leaves with the target's current
     velocity ``v`` and ends at the query position ``q`` (the goal, then the previous
     endpoint), with ``s = t/T`` and the horizon ``T`` in seconds:

     .. math:: a_t = s^2\\, q + T\\, s (1 - s)\\, v

     It is constant velocity where ``q = vT`` and uniform braking to rest where ``q = vT/2``,
     so every mode starts as the agent moves now and bends towards its own goal;
   * ``"line"``: ``a_t = s q``, constant speed towards the query position, whatever the
     agent's speed;
   * ``"previous"``: every layer after the first is anchored on the previous layer's means
     (detached), ``μ^j_t = μ^{j-1}_t + Δμ^j_t``, and refines that path.

The query positional embedding is learned: an MLP of the sine encoding of the query position.
The query position and the path of ``η`` come from the previous layer **detached**: each
layer is supervised on its own (deep supervision) and refines an anchor it does not move.

Taught in notebook 08 (``notebooks/08_intention_goals_decoder.ipynb``).

Deviations from the paper (``book/deviations.md``): the target-token fusion in step 3 and the
all-agents keys follow MTR; the search sizes are MTR's for the map (256 + 128) and ours for
LiDAR; the paper gives no numbers. The first layer has no self-attention: its queries'
content is zero (``F_d^0 = 0``), so Eq. (5) would attend over zero values and add only a
constant. One width ``C_dec = C`` (MTR: 512). The anchored means (the paper and MTR regress
``μ`` directly; a direct head did not fit its own training scenes, ``tests/test_overfit.py``;
the kinematic anchor beat the line on every type and horizon of the quick protocol,
``benchmarks/protocol_variant.py``) and the detached query positions (MTR keeps their
gradient) are ours.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from mgtr_ref.model.attention import masked_attention, merge_heads, split_heads
from mgtr_ref.model.dropout import Dropout
from mgtr_ref.model.encoder import EncoderOutput
from mgtr_ref.model.intention_goals import goal_type_index
from mgtr_ref.model.local_attention import distances, smallest
from mgtr_ref.model.polyline_encoder import mlp
from mgtr_ref.model.positional_encoding import sine_encoding

ANCHORS = ("line", "previous", "kinematic")
GMM_CHANNELS = 7  # μx, μy, log σx, log σy, ρ, vx, vy
MEAN, LOG_SIGMA, RHO, VELOCITY = slice(0, 2), slice(2, 4), 4, slice(5, 7)  # GMM channels


@dataclass(frozen=True)
class DecoderConfig:
    """Intention queries, context search and heads (Sec. III-C, IV-B)."""

    num_goals: int = 64             # K intention goals per type (Sec. IV-B)
    num_layers: int = 6             # decoder layers (Sec. IV-B)
    num_heads: int = 8              # (MTR)
    ffn_dim: int = 1024             # (MTR uses 4 d)
    dropout: float = 0.1            # (MTR)
    num_motion_map_tokens: int = 256      # |θ| of map tokens near τ v (MTR: 256 base)
    num_trajectory_map_tokens: int = 128  # |η| of map tokens per query (MTR: 128)
    num_motion_lidar_tokens: int = 128    # |θ| of LiDAR tokens (ours: half of Ñ_l = 256)
    num_trajectory_lidar_tokens: int = 64  # |η| of LiDAR tokens per query (ours: Ñ_l / 4)
    trajectory_stride: int = 10     # waypoints of the predicted path used by η (every 1 s)
    future_steps: int = 80          # T
    num_modes: int = 6              # trajectories kept by NMS (the challenge's 6)
    nms_distance: tuple[float, float, float] = (2.5, 2.5, 2.5)  # m per type veh/ped/cyc (MTR)
    anchor: str = "kinematic"       # the means' anchor (module docstring; ours): "kinematic",
    #                                 "line" (t/T q) or "previous" (the last layer's means)

    def __post_init__(self) -> None:
        if self.anchor not in ANCHORS:
            raise ValueError(f"anchor must be one of {ANCHORS}, got {self.anchor!r}")


@dataclass
class DecoderOutput:
    """Per decoder layer (deep supervision), a list over layers of:"""

    logits: list[torch.Tensor]       # (B, K) classification logits
    trajectories: list[torch.Tensor]  # (B, K, T, 7) GMM parameters, agent frame
    query_positions: list[torch.Tensor]  # (B, K, 2) query position each layer started from


def nearest_to_points(token_xy, token_mask, points, count: int) -> torch.Tensor:
    """Membership mask of the ``count`` valid tokens nearest to any of ``points``: θ and η
    of Eq. (7).

    token_xy (B, N, 2), token_mask (B, N), points (B, Q, W, 2) -> (B, Q, N) bool."""
    b, q, w, _ = points.shape
    d = distances(points.flatten(1, 2), token_xy).view(b, q, w, -1).amin(2)  # (B, Q, N)
    d = d.masked_fill(~token_mask[:, None], float("inf"))
    dist, index = smallest(d, min(count, token_xy.shape[1]))                 # (B, Q, S)
    member = torch.zeros_like(d, dtype=torch.bool)                       # (B, Q, N)
    return member.scatter_(2, index, torch.isfinite(dist))


def _logit_head(d: int) -> nn.Sequential:
    """MLP([d, d, 1]) without the last bias: a bias shared by the K logits cancels in their
    softmax, so it would never get a gradient."""
    head = mlp([d, d, 1], final_activation=False)
    head[-1] = nn.Linear(d, 1, bias=False)
    return head


class DecoderLayer(nn.Module):
    """Eqs. (5)-(6) and the fusion of one decoder layer (module docstring, steps 1-3)."""

    def __init__(self, d: int, heads: int, ffn: int, dropout: float, first: bool = False):
        super().__init__()
        self.self_attn = (None if first else
                          nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True))
        self.cross_q, self.cross_k, self.cross_v = (nn.Linear(d, d) for _ in range(3))
        self.cross_o = nn.Linear(d, d)
        self.h = heads
        self.fuse = mlp([2 * d, ffn, d], final_activation=False)
        self.norms = nn.ModuleList(nn.LayerNorm(d) if i or not first else nn.Identity()
                                   for i in range(3))
        self.drop = Dropout(dropout)

    def cross_attention(self, query, context, keys):
        """query (B, K, C); context (B, N, C) encoder tokens with their PE; keys (B, K, N)
        bool, each query's γ (never empty: it holds the target's own token) -> (B, K, C).
        Without dropout on the attention weights (inference; training with ``dropout = 0``)
        torch's fused ``scaled_dot_product_attention`` computes it."""
        q = split_heads(self.cross_q(query), self.h)                        # (B, h, K, dh)
        k = split_heads(self.cross_k(context), self.h)                      # (B, h, N, dh)
        v = split_heads(self.cross_v(context), self.h)
        if self.training and self.drop.p > 0:   # our dropout on the weights: written out
            out = masked_attention(q, k, v, keys[:, None], self.drop)       # (B, h, K, dh)
        else:                                   # the same function in the fused kernel
            out = nn.functional.scaled_dot_product_attention(
                q, k, v, attn_mask=keys[:, None])                           # (B, h, K, dh)
        return self.cross_o(merge_heads(out))

    def forward(self, content, query_pe, context, keys, target_token):
        if self.self_attn is None:   # first layer: F_d^0 = 0, so V = 0 and Eq. (5) adds nothing
            f_i = content
        else:
            x = content + query_pe                                          # Eq. (5)
            attended, _ = self.self_attn(x, x, content, need_weights=False)
            f_i = self.norms[0](content + self.drop(attended))
        cross = self.cross_attention(f_i + query_pe, context, keys)         # Eq. (6)
        f_c = self.norms[1](f_i + self.drop(cross))
        fused = self.fuse(torch.cat([f_c, target_token[:, None].expand_as(f_c)], -1))
        return self.norms[2](f_c + self.drop(fused))


class MGTRDecoder(nn.Module):
    """Intention queries refined over ``num_layers`` layers, with GMM heads on each."""

    def __init__(self, d: int, config: DecoderConfig, goals: torch.Tensor,
                 search_horizon: float,
                 fixed_offsets: dict[str, tuple[float, float]] | None):
        super().__init__()
        self.config, self.search_horizon = config, search_horizon
        self.fixed_offsets = fixed_offsets       # {"map": (x, y), "lidar": (x, y)} or None
        assert goals.shape[1] == config.num_goals, (goals.shape, config.num_goals)
        self.register_buffer("goals", goals.float())                       # (3, K, 2)
        self.query_pe = mlp([d, d, d], final_activation=False)             # learned goal PE
        self.layers = nn.ModuleList(DecoderLayer(d, config.num_heads, config.ffn_dim,
                                                 config.dropout, first=i == 0)
                                    for i in range(config.num_layers))
        self.cls_heads = nn.ModuleList(_logit_head(d) for _ in range(config.num_layers))
        self.reg_heads = nn.ModuleList(mlp([d, d, config.future_steps * GMM_CHANNELS],
                                           final_activation=False)
                                       for _ in range(config.num_layers))
        t = config.future_steps
        self.register_buffer("anchor_fraction", torch.arange(1, t + 1) / t, persistent=False)

    def goals_for(self, target_types: torch.Tensor) -> torch.Tensor:
        """(B,) ObjectType -> (B, K, 2) goals (vehicle goals for other types)."""
        return self.goals[goal_type_index(target_types)]

    def search_centre(self, target_velocity: torch.Tensor, kind: str = "map") -> torch.Tensor:
        """(B, 2) centre of θ for tokens of ``kind`` ("map", "lidar") in the agent's frame:
        ``τ v``, or the fixed offset of that kind (``InputConfig.fixed_offset``,
        ``lidar_fixed_offset``), the same centres as the encoder's context search."""
        if self.fixed_offsets is not None:
            offset = self.fixed_offsets[kind]
            return target_velocity.new_tensor(offset).expand_as(target_velocity)
        return self.search_horizon * target_velocity

    def kinematic_anchor(self, position, velocity) -> torch.Tensor:
        """(B, K, 2) query positions, (B, 2) current velocity -> (B, K, T, 2): the quadratic
        path that leaves with the current velocity and ends at the query position."""
        s = self.anchor_fraction[:, None]                                   # (T, 1)
        horizon = self.config.future_steps * 0.1                        # s (10 Hz)
        return (s ** 2 * position[:, :, None]                               # (B, K, T, 2)
                + (horizon * s * (1 - s)) * velocity[:, None, None])        # (B, 1, T, 2)

    def context_keys(self, enc: EncoderOutput, centres, path) -> torch.Tensor:
        """γ of every query as a (B, K, N) key mask: all agents, and per kind θ ∪ η.

        centres: (B, 2) centres of θ, map's then LiDAR's; path (B, K, W, 2) waypoints of each
        query for η."""
        cfg, a, m = self.config, enc.num_agents, enc.num_map
        xy, mask = enc.positions[..., :2], enc.mask                          # (B, N, 2), (B, N)
        b, k = path.shape[:2]
        parts = [mask[:, None, :a].expand(b, k, a)]                          # every agent
        kinds = ((a, a + m, cfg.num_motion_map_tokens, cfg.num_trajectory_map_tokens),
                 (a + m, xy.shape[1], cfg.num_motion_lidar_tokens,
                  cfg.num_trajectory_lidar_tokens))
        for (lo, hi, n_theta, n_eta), centre in zip(kinds, centres, strict=True):  # map, LiDAR
            if hi == lo:
                continue
            theta = nearest_to_points(xy[:, lo:hi], mask[:, lo:hi], centre[:, None, None],
                                      n_theta)                                # (B, 1, n)
            eta = nearest_to_points(xy[:, lo:hi], mask[:, lo:hi], path, n_eta)  # (B, K, n)
            parts.append(theta | eta)                                        # Eq. (7)
        return torch.cat(parts, -1)                                          # (B, K, N)

    def forward(self, enc: EncoderOutput, target_types, target_velocity) -> DecoderOutput:
        """enc: the encoder's output; target_types (B,); target_velocity (B, 2) agent frame."""
        cfg = self.config
        tokens = torch.cat([enc.agent_tokens, enc.tokens[:, enc.num_agents:]], 1)  # F_e
        context = tokens + sine_encoding(enc.positions[..., :2], tokens.shape[-1])  # + PE
        centres = [self.search_centre(target_velocity, kind) for kind in ("map", "lidar")]
        position = self.goals_for(target_types)                            # (B, K, 2)
        path = position[:, :, None]                                        # (B, K, 1, 2)
        content = torch.zeros_like(position[..., :1].expand(-1, -1, tokens.shape[-1]))
        out = DecoderOutput([], [], [])
        for layer, cls, reg in zip(self.layers, self.cls_heads, self.reg_heads, strict=True):
            keys = self.context_keys(enc, centres, path)                    # γ (B, K, N)
            pe = self.query_pe(sine_encoding(position, tokens.shape[-1]))    # (B, K, C)
            content = layer(content, pe, context, keys, enc.agent_tokens[:, 0])
            gmm = reg(content).view(*content.shape[:2], cfg.future_steps, GMM_CHANNELS)
            if cfg.anchor == "previous" and out.trajectories:               # refine its path
                anchor = out.trajectories[-1][..., MEAN].detach()
            elif cfg.anchor == "kinematic":
                anchor = self.kinematic_anchor(position, target_velocity)    # (B, K, T, 2)
            else:
                anchor = self.anchor_fraction[:, None] * position[:, :, None]  # (B, K, T, 2)
            gmm = torch.cat([gmm[..., MEAN] + anchor, gmm[..., 2:]], -1)     # μ_t = a_t + Δμ_t
            out.logits.append(cls(content)[..., 0])
            out.trajectories.append(gmm)
            out.query_positions.append(position)
            waypoints = gmm[:, :, cfg.trajectory_stride - 1:: cfg.trajectory_stride, MEAN]
            path, position = waypoints.detach(), gmm[:, :, -1, MEAN].detach()  # next layer's
        return out
