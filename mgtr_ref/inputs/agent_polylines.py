"""Agent polylines P_A (paper Sec. III-A.1, Eq. 1): every agent's history in a target's frame.

Each agent's last ``T_h = 11`` states (1.1 s at 10 Hz, up to and including now) become a polyline
of ``T_h`` points, each with ``C_a = 30`` features in the target agent's frame (Γ, ``frames``):

    ====  =======================================================================
    0-2   x, y, z
    3-5   length, width, height
    6-7   sin, cos of the heading
    8-9   vx, vy
    10-11 ax, ay = (v_t - v_{t-1}) / Δt   over valid pairs only (a step whose previous
          step is invalid, the first one included, copies the pair (t, t+1); 0 if t+1 is
          invalid too)
    12-14 object type one-hot: vehicle, pedestrian, cyclist
    15-16 is the target agent, is the self-driving car
    17-27 time-step one-hot (11)
    28    time in seconds relative to the first history step (0 ... 1.0)
    29    valid
    ====  =======================================================================

Invalid steps are all zeros (zero padding of short tracks, as the paper says). Agents with no
valid history step are left out; the target agent is always index 0, the others follow by
distance to it, up to ``max_agents``. The ground-truth future (80 steps of x, y, vx, vy, in the
same frame) of every agent is kept for the future-state loss (Sec. III-B.2, III-D).

Taught in notebook 03 (``notebooks/03_polylines.ipynb``).

Deviations from the paper: the feature list follows MTR's (the paper says "position, velocity,
3D bounding box size, heading angle, object type, etc."), with MTR's pedestrian one-hot typo
fixed and validity as a feature (``book/deviations.md``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mgtr_ref.inputs.config import InputConfig
from mgtr_ref.inputs.frames import AgentFrame
from mgtr_ref.scenario import (STATE_HEADING, STATE_SIZE, STATE_VELOCITY, STATE_XY, STATE_XYZ,
                               ObjectType, Scenario)

NUM_AGENT_FEATURES = 30  # C_a
# Named channels of the feature table above (history features) and of the future (x, y, vx, vy).
POSITION, SIZE, HEADING = slice(0, 3), slice(3, 6), slice(6, 8)
VELOCITY, ACCELERATION, TYPE_ONE_HOT = slice(8, 10), slice(10, 12), slice(12, 15)
IS_TARGET, IS_SDC, TIME_ONE_HOT, TIME, VALID = 15, 16, slice(17, 28), 28, 29
FUTURE_POSITION, FUTURE_VELOCITY = slice(0, 2), slice(2, 4)
_TYPES = (ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.CYCLIST)


@dataclass(frozen=True)
class AgentPolylines:
    """The agent inputs of one target agent (index 0 is the target)."""

    features: np.ndarray        # (A, T_h, C_a) float32
    mask: np.ndarray            # (A, T_h) bool valid steps
    positions: np.ndarray       # (A, 3) float32 last valid history position (token position)
    track_indices: np.ndarray   # (A,) int64 index into Scenario.tracks
    object_types: np.ndarray    # (A,) int64 ObjectType
    future: np.ndarray          # (A, T, 4) float32 x, y, vx, vy after now
    future_mask: np.ndarray     # (A, T) bool


def target_frame(scenario: Scenario, track_index: int) -> AgentFrame:
    """The frame of a track at the current step (origin and heading of its state)."""
    state = scenario.tracks.states[track_index, scenario.current_time_index]
    return AgentFrame(origin=state[STATE_XYZ].copy(), heading=float(state[STATE_HEADING]))


def _select_agents(scenario: Scenario, target: int, config: InputConfig) -> np.ndarray:
    """Track indices with a valid history step: the target first, then nearest first."""
    now = scenario.current_time_index
    history = scenario.tracks.valid[:, now - config.history_steps + 1: now + 1]   # (A, T_h)
    candidates = np.flatnonzero(history.any(1))
    last = np.argmax(np.cumsum(history[candidates], 1), 1)                        # last valid
    pos = scenario.tracks.states[candidates, now - config.history_steps + 1 + last,
                                 STATE_XY]
    dist = np.hypot(*(pos - scenario.tracks.states[target, now, STATE_XY]).T)
    dist[candidates == target] = -1.0
    return candidates[np.argsort(dist, kind="stable")][: config.max_agents]


def _acceleration(vel: np.ndarray, mask: np.ndarray, dt: float = 0.1) -> np.ndarray:
    """(A, T_h, 2) velocities, (A, T_h) validity -> accelerations from valid pairs only.

    ``(v_t - v_{t-1}) / Δt`` where steps t-1 and t are both valid; a step without a valid
    previous step (the first of the history or the first after a gap) takes the value of the
    pair (t, t+1), and 0 where step t+1 is invalid too (MTR differences across gaps, giving the
    invalid step's zeros as a 60-70 m/s² jump)."""
    pair = np.zeros_like(mask)
    pair[:, 1:] = mask[:, 1:] & mask[:, :-1]                                       # (A, T_h)
    acc = np.zeros_like(vel)
    acc[:, 1:] = (vel[:, 1:] - vel[:, :-1]) / dt
    acc[~pair] = 0.0
    for t in range(vel.shape[1] - 1):  # copy the pair (t, t+1) where (t-1, t) is not one
        fill = mask[:, t] & ~pair[:, t] & pair[:, t + 1]
        acc[fill, t] = acc[fill, t + 1]
    return acc


def agent_polylines(scenario: Scenario, target: int, config: InputConfig) -> AgentPolylines:
    """P_A of Eq. (1) for one target track (see the module docstring)."""
    now, th = scenario.current_time_index, config.history_steps
    frame = target_frame(scenario, target)
    idx = _select_agents(scenario, target, config)                                 # (A,)
    states = scenario.tracks.states[idx, now - th + 1: now + 1]                    # (A, T_h, 9)
    mask = scenario.tracks.valid[idx, now - th + 1: now + 1]                       # (A, T_h)
    vel = frame.vectors(states[..., STATE_VELOCITY])                               # (A, T_h, 2)
    acc = _acceleration(vel, mask)                                                 # (A, T_h, 2)
    heading = frame.headings(states[..., STATE_HEADING])
    types = scenario.tracks.object_types[idx]
    a = len(idx)
    one_hot_type = (types[:, None] == np.array(_TYPES)).astype(np.float32)        # (A, 3)
    flags = np.stack([idx == target, idx == scenario.sdc_track_index], -1)         # (A, 2)
    time_hot = np.broadcast_to(np.eye(th, dtype=np.float32), (a, th, th))
    seconds = np.broadcast_to(np.arange(th, dtype=np.float32) * 0.1, (a, th))[..., None]
    features = np.concatenate([
        frame.points(states[..., STATE_XYZ]), states[..., STATE_SIZE], np.sin(heading)[..., None],
        np.cos(heading)[..., None], vel, acc,
        np.broadcast_to(one_hot_type[:, None], (a, th, 3)),
        np.broadcast_to(flags[:, None].astype(np.float32), (a, th, 2)), time_hot, seconds,
        mask[..., None]], -1).astype(np.float32)                                   # (A, T_h, 30)
    features[~mask] = 0.0
    last = th - 1 - np.argmax(mask[:, ::-1], 1)                                    # (A,)
    future = scenario.tracks.states[idx, now + 1:]                                 # (A, T, 9)
    fut = np.concatenate([frame.points(future[..., STATE_XYZ])[..., :2],
                          frame.vectors(future[..., STATE_VELOCITY])], -1)            # (A, T, 4)
    fut_mask = scenario.tracks.valid[idx, now + 1:]
    fut[~fut_mask] = 0.0
    return AgentPolylines(features=features, mask=mask, positions=features[np.arange(a), last, :3],
                          track_indices=idx.astype(np.int64), object_types=types.astype(np.int64),
                          future=fut.astype(np.float32), future_mask=fut_mask)
