"""Cleaning SUMO's tracks into physical ones: vehicle headings and pedestrian jumps.

SUMO reports a vehicle's front bumper and a heading that can jump by tenths of a radian where a
vehicle enters a junction lane; and its pedestrian model moves walkers by metres in one step
on walking areas. ``smooth_headings`` and ``repair_walker`` fix both, per track.

Deviations from the paper: none (simulated data; see ``book/deviations.md``, row 32).
"""
from __future__ import annotations

import numpy as np

STEP = 0.1  # s


def smooth_headings(states: np.ndarray, window: int = 5) -> np.ndarray:
    """Re-derive box centres of one track with a moving-average heading (its steps in order).

    SUMO's heading can jump by tenths of a radian from one step to the next where a vehicle
    moves from a lane onto a junction lane; moving the box centre from the front bumper along
    such a heading would make long vehicles jump sideways. states: (S, 9) valid steps only."""
    if len(states) < 3:
        return states
    front = states[:, :2] + states[:, 3:4] / 2 * np.stack([np.cos(states[:, 6]),
                                                           np.sin(states[:, 6])], 1)
    raw = np.unwrap(states[:, 6])
    pad = np.pad(raw, window // 2, mode="edge")
    heading = np.convolve(pad, np.ones(window) / window, mode="valid")   # (S,)
    speed = np.hypot(states[:, 7], states[:, 8])
    out = states.copy()
    direction = np.stack([np.cos(heading), np.sin(heading)], 1)
    out[:, :2] = front - states[:, 3:4] / 2 * direction
    out[:, 6] = (heading + np.pi) % (2 * np.pi) - np.pi
    out[:, 7:9] = speed[:, None] * direction
    return out


def repair_walker(states: np.ndarray, max_step: float = 0.25) -> np.ndarray:
    """Spread SUMO's pedestrian jumps over time; derive velocity and heading from motion.

    SUMO's pedestrian model sometimes moves a walker by metres in one step where it crosses a
    walking area. Each such jump is replaced by a straight walk over enough steps that no step
    exceeds ``max_step`` (2.5 m/s), centred on the jump. states: (S, 9) valid steps in order."""
    xy = states[:, :2].copy()
    for t in np.flatnonzero(np.linalg.norm(np.diff(xy, axis=0), axis=1) > max_step):
        jump = float(np.linalg.norm(xy[t + 1] - xy[t]))
        half = int(np.ceil(jump / max_step / 2)) + 2
        a, b = max(t - half, 0), min(t + 1 + half, len(xy) - 1)
        frac = (np.arange(a, b + 1) - a) / max(b - a, 1)
        xy[a: b + 1] = xy[a] + frac[:, None] * (xy[b] - xy[a])
    out = states.copy()
    out[:, :2] = xy
    if len(xy) > 1:
        out[:, 7:9] = np.gradient(xy, STEP, axis=0)
    speed = np.hypot(out[:, 7], out[:, 8])
    heading = np.where(speed > 0.2, np.arctan2(out[:, 8], out[:, 7]), np.nan)
    filled = np.where(np.isnan(heading), np.nan, heading)
    for t in range(len(filled)):  # keep the last heading while standing
        if np.isnan(filled[t]):
            filled[t] = filled[t - 1] if t else states[0, 6]
    out[:, 6] = filled
    return out
