"""Configuration of the MGTR encoder (paper Sec. III-B); decoder fields join in Sec. III-C.

Defaults are the paper's values where it states them (6 layers, k = 32 neighbours, Sec. IV-B)
and MTR's where it does not (d = 256, 8 heads, FFN 1024, dropout 0.1, polyline encoder sizes;
``book/reference.md``, section 6). ``paper()`` returns them; ``laptop()`` and
``tiny()`` are smaller for CPU training and tests.

Deviations from the paper: see ``book/deviations.md`` (MTR's values where the paper is silent).
"""
from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass(frozen=True)
class EncoderConfig:
    """The token encoders and the local-attention Transformer encoder (Sec. III-A, III-B)."""

    d_model: int = 256              # C, token width (MTR)
    num_heads: int = 8              # attention heads (MTR)
    num_layers: int = 6             # encoder layers (Sec. IV-B)
    num_neighbors: int = 32         # k of the local self-attention κ(·) (Sec. IV-B)
    ffn_dim: int = 1024             # FFN hidden width (MTR)
    dropout: float = 0.1            # (MTR)
    agent_hidden: int = 256         # agent polyline encoder width (MTR)
    agent_pre_layers: int = 1       # point-wise layers before the first max-pool (MTR)
    map_hidden: int = 64            # map polyline encoder width (MTR)
    map_pre_layers: int = 3         # (MTR)
    lidar_hidden: int = 256         # hidden width of the LiDAR token MLP (ours)
    future_steps: int = 80          # T of the future-state head (Sec. III-B.2)
    future_hidden: int = 512        # width of the future-state MLPs (MTR)
    use_lidar: bool = True          # include LiDAR tokens (ablation "+ multi-granular LiDAR")
    lidar_input_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)  # multipliers of the 57-d
    #   voxel feature's parts before the voxel MLPs: learned features, class one-hot, centre
    #   (ours; 1, 1, 1: as the extractor gives them, std about 4, 0.1-0.5 and 19/5/1.4 m)
    attention_chunk: int = 256      # query tokens processed at once (bounds memory; ours)


def paper() -> EncoderConfig:
    return EncoderConfig()


def laptop() -> EncoderConfig:
    return replace(EncoderConfig(), d_model=128, num_heads=4, ffn_dim=512, num_layers=4,
                   num_neighbors=16, agent_hidden=128, map_hidden=64, lidar_hidden=128,
                   future_hidden=256)


def small() -> EncoderConfig:
    """Width 64, 3 layers, no dropout (the Table III protocols train for minutes)."""
    return replace(EncoderConfig(), d_model=64, num_heads=4, ffn_dim=128, num_layers=3,
                   num_neighbors=16, agent_hidden=64, map_hidden=32, lidar_hidden=64,
                   future_hidden=64, dropout=0.0)


def tiny() -> EncoderConfig:
    return replace(EncoderConfig(), d_model=32, num_heads=4, ffn_dim=64, num_layers=2,
                   num_neighbors=8, agent_hidden=32, map_hidden=16, lidar_hidden=32,
                   future_hidden=32, dropout=0.0)
