"""Motion-aware context search (paper Sec. III-A.3): which map and LiDAR tokens an agent sees.

The raw token count ``N_a + Σ N_m^(i) + Σ N_l^(i)`` is far too large for the encoder, so each
agent of interest keeps the ``Ñ_m = 768`` map tokens and ``Ñ_l = 256`` LiDAR tokens nearest to a
*search centre*, over all granularities together. MTR puts that centre at a fixed offset of
30 m ahead of the agent (``fixed_offset``, the ablation baseline of Table III) for its map;
MTR reads no LiDAR, and the paper does not say where its rows before the motion-aware search
look for LiDAR tokens. Ours look around the agent itself (``lidar_fixed_offset = (0, 0)``):
a LiDAR token budget is spent where LiDAR can tell what the map cannot, the agent's own
surroundings, and with ``small``'s 64 tokens a centre 30 m ahead kept almost nothing of a
pedestrian's path (``book/deviations.md``, row 17). MGTR instead
"uses its current velocity to project a future distance as the context token search prior":

.. math::  c = p_{T_0} + \\tau \\, v_{T_0}

The paper does not give the horizon ``τ``. We use ``τ = 4 s`` (``InputConfig.search_horizon``):
the constant-velocity position half-way through the 8 s future, so that the nearest tokens
spread around the middle of the likely path and cover it from now to 8 s. A parked car or a
standing pedestrian searches around itself; a car at 20 m/s searches 80 m ahead.

Distances are measured in the ground plane (x, y) between the centre and token positions.

Taught in notebook 06 (``notebooks/06_motion_aware_context_search.ipynb``).

Deviations from the paper: ``τ`` is our choice (``book/deviations.md``).
"""
from __future__ import annotations

import numpy as np

from mgtr_ref.inputs.config import InputConfig


def search_centre(position: np.ndarray, heading: float, velocity: np.ndarray,
                  config: InputConfig, kind: str = "map") -> np.ndarray:
    """(2,) world xy where the agent looks for tokens of ``kind`` ("map" or "lidar")."""
    if kind not in ("map", "lidar"):
        raise ValueError(f"search_centre: kind must be 'map' or 'lidar', got {kind!r}")
    if config.context_search == "fixed_offset":
        c, s = np.cos(heading), np.sin(heading)
        ox, oy = config.fixed_offset if kind == "map" else config.lidar_fixed_offset
        return position[:2] + np.array([c * ox - s * oy, s * ox + c * oy])
    return position[:2] + config.search_horizon * np.asarray(velocity[:2], np.float64)


def nearest_tokens(token_xy: np.ndarray, centre: np.ndarray, count: int) -> np.ndarray:
    """Indices of the ``count`` tokens nearest to ``centre``, nearest first.

    token_xy (T, 2), centre (2,) -> (min(T, count),) int64."""
    if len(token_xy) == 0:
        return np.zeros(0, np.int64)
    dist = np.hypot(token_xy[:, 0] - centre[0], token_xy[:, 1] - centre[1])
    if len(dist) > count:
        part = np.argpartition(dist, count - 1)[:count]
        return part[np.argsort(dist[part], kind="stable")].astype(np.int64)
    return np.argsort(dist, kind="stable").astype(np.int64)
