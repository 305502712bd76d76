"""The positive control of the LiDAR step: LiDAR-only markers along the true futures of a
fraction of the targets (``mgtr-ref simulate --lidar-cue P``).

A negative result on the paper's LiDAR claim means something only if the pipeline could have
found a LiDAR effect where one exists. With ``--lidar-cue P`` the information a prediction
needs is put, by construction, in the LiDAR and nowhere else: every sweep of a scene also sees a
row of thin posts (``CUE_CLASS``, ``CUE_SIZE``) every ``CUE_SPACING`` m of arc length along the
future path (the steps after the current one) of each *cued* target, from ``CUE_SPACING`` m
ahead of it to the end of its track. The map, the tracks and the traffic are the scenes' own:
the posts exist for the LiDAR only.

A target is cued when a hash of its scene's town-level id and its track id falls below ``P``
(``is_cued``), so the choice depends on the data alone, never on the workers; ``P = 0`` gives
the scenes of a run without the option, bit for bit, and ``P = 1`` cues every target. The
manifest lists the cued targets of each scene (``lidar_cued``: scenario id -> track ids).

Taught in notebook 02 (``notebooks/02_sample_town.ipynb``).

Deviations from the paper: none (a control of our own; ``book/deviations.md``).
"""
from __future__ import annotations

import hashlib

import numpy as np

from mgtr_ref.scenario import (STATE_HEADING, STATE_SIZE, STATE_XY, STATE_XYZ, LidarClass,
                               Scenario)
from mgtr_ref.town.scenes import CURRENT
from mgtr_ref.town.world import Boxes

CUE_CLASS = LidarClass.POLE
CUE_SIZE = (0.3, 0.3, 1.5)      # m: length, width, height of a post
CUE_SPACING = 2.0               # m of arc length between posts along a future path


def is_cued(scene_id: str, track_id: int, p: float) -> bool:
    """Whether the target ``track_id`` of the scene ``scene_id`` (its town-level id,
    ``town<NNNN>_<KKK>``) is cued at rate ``p``: a uniform draw from a hash of both."""
    if p <= 0:
        return False
    digest = hashlib.sha1(f"{scene_id}/{int(track_id)}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0 ** 64 < p


def cued_tracks(scene: Scenario, p: float) -> list[int]:
    """Track indices of the scene's cued targets (``tracks_to_predict`` order)."""
    ids = scene.tracks.ids
    return [r.track_index for r in scene.tracks_to_predict
            if is_cued(scene.scenario_id, int(ids[r.track_index]), p)]


def path_posts(states: np.ndarray, valid: np.ndarray, spacing: float = CUE_SPACING
               ) -> np.ndarray:
    """(T, 9) states and (T,) valid of one track -> (M, 7) posts (x, y, z_bottom, length,
    width, height, heading) every ``spacing`` m along its valid positions after ``CURRENT``,
    measured from its position at ``CURRENT``; none if it was not valid then."""
    if not valid[CURRENT]:
        return np.zeros((0, 7))
    steps = np.r_[CURRENT, CURRENT + 1 + np.flatnonzero(valid[CURRENT + 1:])]
    xy = states[steps][:, STATE_XY]
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]
    at = np.arange(spacing, arc[-1] + 1e-9, spacing)                  # (M,) arc lengths
    if not len(at):
        return np.zeros((0, 7))
    x, y = np.interp(at, arc, xy[:, 0]), np.interp(at, arc, xy[:, 1])
    segment = np.clip(np.searchsorted(arc, at) - 1, 0, len(arc) - 2)
    step = xy[segment + 1] - xy[segment]
    heading = np.where(np.hypot(*step.T) > 0, np.arctan2(step[:, 1], step[:, 0]),
                       states[CURRENT, STATE_HEADING])
    z, height = states[CURRENT, STATE_XYZ][2], states[CURRENT, STATE_SIZE][2]
    bottom = z - height / 2                                           # the ground under it now
    length, width, height = CUE_SIZE
    return np.column_stack([x, y, np.full_like(x, bottom), np.full_like(x, length),
                            np.full_like(x, width), np.full_like(x, height), heading])


def cue_boxes(scene: Scenario, tracks: list[int]) -> Boxes:
    """The posts along the futures of ``tracks`` (``cued_tracks``), as LiDAR boxes."""
    t = scene.tracks
    posts = [path_posts(t.states[i], t.valid[i]) for i in tracks]
    params = np.concatenate(posts) if posts else np.zeros((0, 7))
    return Boxes(params, np.full(len(params), CUE_CLASS, np.uint8))
