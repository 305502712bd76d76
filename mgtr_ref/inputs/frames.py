"""The coordinate transformation Γ of Eqs. (1)-(2): world frame -> a target agent's frame.

MGTR is agent-centric (Sec. III-A): for each agent of interest, every input (other agents'
histories, map polylines, LiDAR voxels) is expressed in that agent's frame, with the origin at
its current position and the x axis along its current heading ``h``::

    Γ(p) = R(-h) (p - o),      R(a) = [[cos a, -sin a], [sin a, cos a]]

Heights are shifted by the agent's z only; headings are reduced by ``h``; velocities and
directions are rotated without shifting.

Taught in notebook 03 (``notebooks/03_polylines.ipynb``).

Deviations from the paper: none.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AgentFrame:
    """Origin (x, y, z) and heading of a target agent's frame, in the world frame."""

    origin: np.ndarray   # (3,) float64
    heading: float       # rad, CCW from world +x

    def rotation(self) -> np.ndarray:
        """(2, 2) matrix R(-h): world xy offsets -> agent-frame xy."""
        c, s = np.cos(self.heading), np.sin(self.heading)
        return np.array([[c, s], [-s, c]])

    def points(self, xyz: np.ndarray) -> np.ndarray:
        """(..., 3) world positions -> (..., 3) agent-frame positions, float32."""
        xyz = np.asarray(xyz, np.float64)
        xy = (xyz[..., :2] - self.origin[:2]) @ self.rotation().T            # (..., 2)
        return np.concatenate([xy, xyz[..., 2:3] - self.origin[2]], -1).astype(np.float32)

    def vectors(self, v: np.ndarray) -> np.ndarray:
        """(..., 2) world directions or velocities -> (..., 2) agent frame, float32."""
        return (np.asarray(v, np.float64) @ self.rotation().T).astype(np.float32)

    def headings(self, h: np.ndarray) -> np.ndarray:
        """World headings -> agent-frame headings wrapped to [-π, π)."""
        return ((np.asarray(h, np.float64) - self.heading + np.pi) % (2 * np.pi) - np.pi)

    def to_world(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) agent-frame xy -> world xy (the inverse of ``points``), float64."""
        return np.asarray(xy, np.float64) @ self.rotation() + self.origin[:2]
