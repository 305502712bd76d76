"""The constant-velocity baseline: what a model must beat before its ablation means anything.

``constant_velocity(scenarios)`` predicts, for every track to predict, straight lines along its
current velocity at ``SPEED_FACTORS`` (0.6, 0.76, ..., 1.4) times its current speed, one mode
each, all scored 1/6: the six modes cover a speeding-up or slowing-down agent on a straight
path, and the equal scores say it knows nothing of which. An agent whose current state is
invalid (it cannot be, for a track to predict in WOMD, but a file may say so) keeps its last
valid position and velocity. Turning agents are what it misses; a learned model that does not
beat it on mAP and minFDE has not learned the map.

Taught in notebook 09b (``notebooks/09b_held_out.ipynb``), held-out scenes against constant
velocity, and in notebook 11 (``notebooks/11_ablation.ipynb``).

Deviations from the paper: none (not part of the paper; the Table III runner reports it).
"""
from __future__ import annotations

from typing import Iterable

import numpy as np

from mgtr_ref.predictions import STEPS_10HZ, Predictions
from mgtr_ref.scenario import Scenario

SPEED_FACTORS = np.linspace(0.6, 1.4, 6)
STEP_SECONDS = 0.1


def _current_state(scenario: Scenario, track: int) -> np.ndarray:
    """(9,) the track's state at the current step, else its last valid one before it."""
    now = scenario.current_time_index
    valid = np.flatnonzero(scenario.tracks.valid[track, : now + 1])
    if not len(valid):
        raise ValueError(f"scenario {scenario.scenario_id}: track "
                         f"{int(scenario.tracks.ids[track])} is to be predicted but has no valid "
                         "state up to the current step")
    return scenario.tracks.states[track, valid[-1]]


def constant_velocity(scenarios: Iterable[Scenario]) -> Predictions:
    """Six constant-velocity modes (module docstring) for every track to predict."""
    t = np.arange(1, STEPS_10HZ + 1) * STEP_SECONDS                        # (80,) s
    ids, tracks, indices, trajectories = [], [], [], []
    for scenario in scenarios:
        for required in scenario.tracks_to_predict:
            state = _current_state(scenario, required.track_index)
            velocity = state[7:9]                                          # vx, vy
            path = (state[None, None, :2] + SPEED_FACTORS[:, None, None]
                    * velocity[None, None] * t[None, :, None])            # (6, 80, 2)
            ids.append(scenario.scenario_id)
            tracks.append(int(scenario.tracks.ids[required.track_index]))
            indices.append(required.track_index)
            trajectories.append(path)
    modes = len(SPEED_FACTORS)
    return Predictions(np.array(ids, dtype=str), np.array(tracks, np.int64),
                       np.array(trajectories, np.float32).reshape(-1, modes, STEPS_10HZ, 2),
                       np.full((len(ids), modes), 1 / modes, np.float32),
                       track_index=np.array(indices, np.int64))
