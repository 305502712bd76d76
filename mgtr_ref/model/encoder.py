"""The MGTR encoder (paper Sec. III-A tokens + Sec. III-B): from a ``Batch`` to refined tokens.

1. **Tokens** (Eqs. 1-2): agent polylines -> ``F_A`` (one polyline encoder); map polylines of
   granularity ``i`` -> ``F_M^(i)`` (one encoder per granularity, weights not shared); pooled
   LiDAR voxels of granularity ``i`` -> ``F_L^(i)`` (one MLP per granularity). The selected
   tokens are concatenated, ``N = N_a + Ñ_m + Ñ_l``.
2. **Local-attention encoder** (Eq. 3): ``num_layers`` layers of k-nearest-neighbour
   self-attention with sine positional encoding of the token positions.
3. **Future state enhancement** (Sec. III-B.2): agent tokens become future-aware.

Shape letters: ``B`` samples, ``A`` agents, ``M`` map tokens, ``L`` LiDAR tokens,
``N = A + M + L``, ``C`` = ``d_model``, ``T`` future steps.

Taught in notebook 07 (``notebooks/07_local_attention_encoder.ipynb``).

Deviations from the paper: none beyond its parts'.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from mgtr_ref.inputs.agent_polylines import NUM_AGENT_FEATURES
from mgtr_ref.inputs.config import InputConfig
from mgtr_ref.inputs.lidar_voxels import NUM_VOXEL_FEATURES
from mgtr_ref.inputs.map_polylines import NUM_MAP_FEATURES
from mgtr_ref.inputs.sample import Batch
from mgtr_ref.lidar_net.extractor import CENTRE_SLICE, CLASS_SLICE, FEATURE_SLICE
from mgtr_ref.model.config import EncoderConfig
from mgtr_ref.model.future_state import FutureStateEnhancement
from mgtr_ref.model.local_attention import LocalAttentionLayer, knn, neighbour_mask
from mgtr_ref.model.polyline_encoder import PolylineEncoder, mlp
from mgtr_ref.model.positional_encoding import sine_encoding
from mgtr_ref.model.shapes import bucket, pad_rows


@dataclass
class EncoderOutput:
    """What the decoder reads. Token order: agents, then map, then LiDAR."""

    tokens: torch.Tensor         # (B, N, C) refined tokens F_e
    positions: torch.Tensor      # (B, N, 3) token positions (target frame)
    mask: torch.Tensor           # (B, N) bool real tokens
    agent_tokens: torch.Tensor   # (B, A, C) future-aware agent tokens (index 0: the target)
    future_states: torch.Tensor  # (B, A, T, 4) T_scene, for the auxiliary loss
    num_agents: int              # A
    num_map: int                 # M


def _by_granularity(encoders, inputs, granularity, mask, *extra) -> torch.Tensor:
    """Encode each token with the encoder of its granularity: (B, X, ...) -> (B, X, C)."""
    out = None
    for g, encoder in enumerate(encoders):  # one encoder per granularity (weights not shared)
        sel = mask & (granularity == g)                                      # (B, X)
        n = int(sel.sum())                            # rows padded to a bucket (shapes.py)
        encoded = encoder(*(pad_rows(t[sel], bucket(n))
                            for t in (inputs, *extra)))[:n]                  # (n_g, C)
        if out is None:
            out = encoded.new_zeros(mask.shape + (encoded.shape[-1],))
        out = out.index_put((sel.nonzero(as_tuple=True)), encoded)
    return out


class MGTREncoder(nn.Module):
    """Token encoders + local-attention Transformer encoder + future state enhancement."""

    def __init__(self, inputs: InputConfig, config: EncoderConfig):
        super().__init__()
        d = config.d_model
        self.config = config
        self.agent_encoder = PolylineEncoder(NUM_AGENT_FEATURES, config.agent_hidden, d,
                                             config.agent_pre_layers)
        self.map_encoders = nn.ModuleList(
            PolylineEncoder(NUM_MAP_FEATURES, config.map_hidden, d, config.map_pre_layers)
            for _ in range(inputs.num_map_granularities))
        self.lidar_mlps = nn.ModuleList(  # built only for rows that use LiDAR tokens
            mlp([NUM_VOXEL_FEATURES, config.lidar_hidden, d], final_activation=False)
            for _ in range(inputs.num_lidar_granularities if config.use_lidar else 0))
        learned, classes, centre = config.lidar_input_scale       # per part of the 57-d V
        scale = torch.cat([torch.full((s.stop - s.start,), float(v)) for s, v in
                           ((FEATURE_SLICE, learned), (CLASS_SLICE, classes),
                            (CENTRE_SLICE, centre))])
        self.register_buffer("lidar_scale", scale, persistent=False)            # (57,)
        self.layers = nn.ModuleList(
            LocalAttentionLayer(d, config.num_heads, config.ffn_dim, config.dropout)
            for _ in range(config.num_layers))
        self.future = FutureStateEnhancement(d, config.future_steps, config.future_hidden)

    def tokens(self, batch: Batch):
        """Eqs. (1)-(2): (B, N, C) tokens, (B, N, 3) positions, (B, N) mask."""
        f_a = self.agent_encoder(batch.agent_features, batch.agent_mask)     # F_A (B, A, C)
        f_a = f_a * batch.agent_token_mask[..., None]
        f_m = _by_granularity(self.map_encoders, batch.map_points, batch.map_granularity,
                              batch.map_token_mask, batch.map_point_mask)    # F_M (B, M, C)
        parts = [f_a, f_m]
        pos = [batch.agent_positions, batch.map_positions]
        masks = [batch.agent_token_mask, batch.map_token_mask]
        if self.config.use_lidar:
            f_l = _by_granularity(self.lidar_mlps, batch.lidar_features * self.lidar_scale,
                                  batch.lidar_granularity, batch.lidar_token_mask)  # F_L
            parts.append(f_l)
            pos.append(batch.lidar_positions)
            masks.append(batch.lidar_token_mask)
        return torch.cat(parts, 1), torch.cat(pos, 1), torch.cat(masks, 1)

    def forward(self, batch: Batch) -> EncoderOutput:
        x, positions, mask = self.tokens(batch)                              # (B, N, C)
        index, valid = knn(positions, mask, self.config.num_neighbors,
                           self.config.attention_chunk)                      # κ, once
        pe = sine_encoding(positions[..., :2], x.shape[-1])                  # PE (B, N, C)
        n = x.shape[1]
        allowed = (neighbour_mask(index, valid, n)                           # (B, N, N), once
                   if any(layer._masked_form(n, index.shape[-1]) for layer in self.layers)
                   else None)
        for layer in self.layers:  # Eq. (3), num_layers times
            x = layer(x, pe, index, valid, mask, self.config.attention_chunk, allowed)
        a = batch.agent_features.shape[1]
        agents, future = self.future(x[:, :a], batch.agent_positions, batch.agent_token_mask)
        return EncoderOutput(tokens=x, positions=positions, mask=mask, agent_tokens=agents,
                             future_states=future, num_agents=a,
                             num_map=batch.map_points.shape[1])
