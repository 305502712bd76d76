"""The MGTR decoder (paper Sec. III-C): intention queries, context search γ = η ∪ θ, GMM heads.

For each agent of interest there are ``K`` intention queries, one per intention goal of its
type. Query content starts at zero, ``F_d^0 = 0``; its position is the goal at the first layer
and, afterwards, the endpoint predicted for that mode by the previous layer. Each of the
``num_layers`` layers does:

1. **Self-attention among the K queries** (Eq. 4): ``Q = K = F_d + PE, V = F_d``.
2. **Cross-attention to context** (Eq. 5): ``Q = F_I + PE``, ``K = V = γ(F_e) + PE(γ(F_e))``
   over the encoder's tokens (future-aware agents, map, LiDAR) chosen by (Eq. 6)

   * ``θ``: the motion-aware search, the ``num_motion_tokens`` tokens nearest to the agent's
     search centre ``τ v`` (its frame), shared by all queries;
   * ``η``: the trajectory-aware search, for each query the ``num_trajectory_tokens`` tokens
     nearest to the trajectory this mode predicted at the previous layer (the goal, at layer 1).

   The target agent's own token always takes part, and a token in both sets counts once.
3. A feed-forward fusion of the query with the target agent's token (as MTR), post-norm.
4. **GMM heads** (Eq. 7): ``p = MLP(F_d) ∈ R^K`` and ``T_target = MLP(F_d) ∈ R^{K×T×7}``:
   ``μx, μy, log σx, log σy, ρ, vx, vy`` per step, in the agent's frame.

The query positional embedding is learned: an MLP of the sine encoding of the query position.

Deviations from the paper: the target-token fusion in step 3, the always-present target
token, and the search sizes follow MTR (256 + 128 tokens); the paper gives no numbers. The
first layer has no self-attention: its queries' content is zero (``F_d^0 = 0``), so Eq. (4)
would attend over zero values and add only a constant. One width ``C_dec = C`` (MTR: 512).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from mgtr_ref.model.encoder import EncoderOutput
from mgtr_ref.model.local_attention import gather_tokens
from mgtr_ref.model.polyline_encoder import mlp
from mgtr_ref.model.positional_encoding import sine_encoding

GMM_CHANNELS = 7  # μx, μy, log σx, log σy, ρ, vx, vy


@dataclass(frozen=True)
class DecoderConfig:
    """Intention queries, context search and heads (Sec. III-C, IV-B)."""

    num_goals: int = 64             # K intention goals per type (Sec. IV-B)
    num_layers: int = 6             # decoder layers (Sec. IV-B)
    num_heads: int = 8              # (MTR)
    ffn_dim: int = 1024             # (MTR uses 4 d)
    dropout: float = 0.1            # (MTR)
    num_motion_tokens: int = 256    # |θ|, tokens near the motion-aware centre (MTR: 256 base)
    num_trajectory_tokens: int = 128  # |η| per query, near its predicted path (MTR: 128)
    trajectory_stride: int = 10     # waypoints of the predicted path used by η (every 1 s)
    future_steps: int = 80          # T
    num_modes: int = 6              # trajectories kept by NMS (the challenge's 6)
    nms_distance: tuple[float, float, float] = (2.5, 2.5, 2.5)  # m per type veh/ped/cyc (MTR)


@dataclass
class DecoderOutput:
    """Per decoder layer (deep supervision), a list over layers of:"""

    logits: list[torch.Tensor]       # (B, K) classification logits
    trajectories: list[torch.Tensor]  # (B, K, T, 7) GMM parameters, agent frame
    query_positions: list[torch.Tensor]  # (B, K, 2) query position each layer started from


def nearest_to_points(token_xy, token_mask, points, count: int):
    """Tokens nearest to any of ``points`` (the trajectory-aware search η).

    token_xy (B, N, 2), token_mask (B, N), points (B, K, W, 2) -> index, valid (B, K, S)."""
    d = torch.cdist(points.flatten(1, 2), token_xy)                        # (B, K*W, N)
    d = d.view(points.shape[0], points.shape[1], points.shape[2], -1).amin(2)  # (B, K, N)
    d = d.masked_fill(~token_mask[:, None], float("inf"))
    count = min(count, token_xy.shape[1])
    dist, index = d.topk(count, largest=False, sorted=False)
    return index, torch.isfinite(dist)


class DecoderLayer(nn.Module):
    """Eqs. (4)-(5) and the fusion of one decoder layer (module docstring, steps 1-3)."""

    def __init__(self, d: int, heads: int, ffn: int, dropout: float, first: bool = False):
        super().__init__()
        self.self_attn = (None if first else
                          nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True))
        self.cross_q, self.cross_k, self.cross_v = (nn.Linear(d, d) for _ in range(3))
        self.cross_o = nn.Linear(d, d)
        self.h, self.dh = heads, d // heads
        self.fuse = mlp([2 * d, ffn, d], final_activation=False)
        self.norms = nn.ModuleList(nn.LayerNorm(d) if i or not first else nn.Identity()
                                   for i in range(3))
        self.drop = nn.Dropout(dropout)

    def cross_attention(self, query, context, index, key_valid):
        """query (B, K, C); context (B, N, C) = γ's candidates with their PE; index and
        key_valid (B, K, S) choose each query's keys -> (B, K, C)."""
        b, k, s = index.shape
        c = query.shape[-1]
        q = self.cross_q(query).view(b, k, self.h, 1, self.dh)
        kk = gather_tokens(self.cross_k(context), index)                      # (B, K, S, C)
        v = gather_tokens(self.cross_v(context), index)
        kk = kk.view(b, k, s, self.h, self.dh).transpose(2, 3)              # (B, K, h, S, dh)
        v = v.view(b, k, s, self.h, self.dh).transpose(2, 3)
        scores = (q @ kk.transpose(-1, -2)) / self.dh ** 0.5                # (B, K, h, 1, S)
        scores = scores.masked_fill(~key_valid[:, :, None, None, :], float("-inf"))
        weights = self.drop(torch.softmax(scores, -1).nan_to_num(0.0))
        return self.cross_o((weights @ v).reshape(b, k, c))

    def forward(self, content, query_pe, context, index, key_valid, target_token):
        if self.self_attn is None:   # first layer: F_d^0 = 0, so V = 0 and Eq. (4) adds nothing
            f_i = content
        else:
            x = content + query_pe                                          # Eq. (4)
            attended, _ = self.self_attn(x, x, content, need_weights=False)
            f_i = self.norms[0](content + self.drop(attended))
        cross = self.cross_attention(f_i + query_pe, context, index, key_valid)  # Eq. (5)
        f_c = self.norms[1](f_i + self.drop(cross))
        fused = self.fuse(torch.cat([f_c, target_token[:, None].expand_as(f_c)], -1))
        return self.norms[2](f_c + self.drop(fused))


class MGTRDecoder(nn.Module):
    """Intention queries refined over ``num_layers`` layers, with GMM heads on each."""

    def __init__(self, d: int, config: DecoderConfig, goals: torch.Tensor,
                 search_horizon: float, fixed_offset: tuple[float, float] | None):
        super().__init__()
        self.config, self.search_horizon, self.fixed_offset = config, search_horizon, fixed_offset
        assert goals.shape[1] == config.num_goals, (goals.shape, config.num_goals)
        self.register_buffer("goals", goals.float())                       # (3, K, 2)
        self.query_pe = mlp([d, d, d], final_activation=False)             # learned goal PE
        self.layers = nn.ModuleList(DecoderLayer(d, config.num_heads, config.ffn_dim,
                                                 config.dropout, first=i == 0)
                                    for i in range(config.num_layers))
        self.cls_heads = nn.ModuleList(mlp([d, d, 1], final_activation=False)
                                       for _ in range(config.num_layers))
        self.reg_heads = nn.ModuleList(mlp([d, d, config.future_steps * GMM_CHANNELS],
                                           final_activation=False)
                                       for _ in range(config.num_layers))

    def goals_for(self, target_types: torch.Tensor) -> torch.Tensor:
        """(B,) ObjectType -> (B, K, 2) goals (vehicle goals for other types)."""
        index = (target_types - 1).clamp(0, 2)
        index = torch.where((target_types >= 1) & (target_types <= 3), index, 0)
        return self.goals[index]

    def _motion_set(self, positions, mask, target_velocity):
        """θ: (B, S_θ) tokens nearest the search centre (the agent's frame)."""
        if self.fixed_offset is not None:
            centre = positions.new_tensor(self.fixed_offset).expand(positions.shape[0], 2)
        else:
            centre = self.search_horizon * target_velocity                 # (B, 2)
        index, valid = nearest_to_points(positions[..., :2], mask, centre[:, None, None],
                                         self.config.num_motion_tokens)
        return index[:, 0], valid[:, 0]

    def _context(self, positions, mask, theta, theta_valid, path):
        """γ = η ∪ θ ∪ {target}: (B, K, S) indices and validity for queries on ``path``."""
        b, k = path.shape[:2]
        eta, eta_valid = nearest_to_points(positions[..., :2], mask, path,
                                           self.config.num_trajectory_tokens)  # (B, K, S_η)
        member = torch.zeros_like(mask)
        member.scatter_(1, theta, theta_valid)
        member[:, 0] = True                                                # the target's token
        eta_valid = eta_valid & ~torch.gather(member, 1, eta.flatten(1)).view_as(eta)
        zeros = torch.zeros(b, k, 1, dtype=torch.long, device=path.device)
        index = torch.cat([zeros, theta[:, None].expand(-1, k, -1), eta], -1)
        valid = torch.cat([mask[:, :1, None].expand(-1, k, 1),
                           theta_valid[:, None].expand(-1, k, -1), eta_valid], -1)
        return index, valid

    def forward(self, enc: EncoderOutput, target_types, target_velocity) -> DecoderOutput:
        """enc: the encoder's output; target_types (B,); target_velocity (B, 2) agent frame."""
        cfg = self.config
        tokens = torch.cat([enc.agent_tokens, enc.tokens[:, enc.num_agents:]], 1)  # F_e
        context = tokens + sine_encoding(enc.positions[..., :2], tokens.shape[-1])  # + PE
        theta, theta_valid = self._motion_set(enc.positions, enc.mask, target_velocity)
        position = self.goals_for(target_types)                            # (B, K, 2)
        path = position[:, :, None]                                        # (B, K, 1, 2)
        content = torch.zeros_like(position[..., :1].expand(-1, -1, tokens.shape[-1]))
        out = DecoderOutput([], [], [])
        for layer, cls, reg in zip(self.layers, self.cls_heads, self.reg_heads, strict=True):
            index, valid = self._context(enc.positions, enc.mask, theta, theta_valid, path)
            pe = self.query_pe(sine_encoding(position, tokens.shape[-1]))    # (B, K, C)
            content = layer(content, pe, context, index, valid, enc.agent_tokens[:, 0])
            gmm = reg(content).view(*content.shape[:2], cfg.future_steps, GMM_CHANNELS)
            out.logits.append(cls(content)[..., 0])
            out.trajectories.append(gmm)
            out.query_positions.append(position)
            waypoints = gmm[:, :, cfg.trajectory_stride - 1:: cfg.trajectory_stride, :2]
            path, position = waypoints.detach(), gmm[:, :, -1, :2].detach()  # next layer's
        return out
