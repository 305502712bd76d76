"""Configuration of the model inputs (paper Sec. III-A): polylines, LiDAR voxels, context search.

Every number the paper states is the default here, with the section it comes from; where the
paper is silent, the choice is MTR's (``book/reference.md``, section 6) or our own, and
is listed in ``book/deviations.md``. Presets are plain functions: ``paper()`` holds the paper's
values, ``laptop()`` and ``tiny()`` smaller ones for CPU training and for tests.

Deviations from the paper: see the field comments marked "(ours)" and ``book/deviations.md``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass(frozen=True)
class InputConfig:
    """How a scenario becomes agent, map and LiDAR inputs for one target agent (Sec. III-A)."""

    history_steps: int = 11                 # T_h: steps up to and including T_0 (WOMD, Sec. IV-A)
    max_agents: int = 128                   # N_a cap per sample (WOMD has <= 128 tracks; MTR: none)
    map_point_spacing: float = 0.5          # m between resampled map points (WOMD-like, Sec. IV-B)
    map_polyline_points: tuple[int, ...] = (10, 20)  # N_s^(i): 5 m and 10 m polylines (Sec. IV-B)
    voxel_size: float = 0.4                 # m, base voxel edge (ours: pooled twice to 0.8, 1.6)
    lidar_pool_factors: tuple[int, ...] = (2, 4)  # base voxels per pooled edge: 0.8 m, 1.6 m
    lidar_range: float = 75.0               # m around the sensor kept for voxels (top LiDAR)
    num_map_tokens: int = 768               # Ñ_m, nearest map tokens kept (Sec. IV-B)
    num_lidar_tokens: int = 256             # Ñ_l, nearest LiDAR tokens kept (Sec. IV-B)
    context_search: str = "motion_aware"    # "motion_aware" (Sec. III-A.3) or "fixed_offset" (MTR)
    search_horizon: float = 4.0             # s of constant-velocity projection (ours; see search)
    fixed_offset: tuple[float, float] = (30.0, 0.0)  # m ahead, MTR's CENTER_OFFSET_OF_MAP
    lidar_fixed_offset: tuple[float, float] = (0.0, 0.0)  # m ahead: LiDAR's centre with
    #   "fixed_offset" (ours: around the agent; MTR has no LiDAR, its offset is the map's)

    def __post_init__(self) -> None:
        if self.context_search not in ("motion_aware", "fixed_offset"):
            raise ValueError(f"context_search must be 'motion_aware' or 'fixed_offset', got "
                             f"{self.context_search!r}")

    @property
    def num_map_granularities(self) -> int:
        return len(self.map_polyline_points)

    @property
    def num_lidar_granularities(self) -> int:
        return len(self.lidar_pool_factors)


def paper() -> InputConfig:
    """The paper's inputs: 10- and 20-point map polylines, 0.8/1.6 m LiDAR, 768 + 256 tokens."""
    return InputConfig()


def laptop() -> InputConfig:
    """Fewer tokens for CPU training on the sample town (same granularities as the paper)."""
    return replace(InputConfig(), max_agents=64, num_map_tokens=256, num_lidar_tokens=128)


def small() -> InputConfig:
    """The Table III protocols' inputs (``mgtr_ref.ablation``): a quarter of ``laptop``'s
    agents and half its map and LiDAR tokens, for many short trainings on 2 cores."""
    return replace(InputConfig(), max_agents=32, num_map_tokens=128, num_lidar_tokens=64)


def tiny() -> InputConfig:
    """Small enough for unit tests and notebooks."""
    return replace(InputConfig(), max_agents=32, num_map_tokens=64, num_lidar_tokens=32)
