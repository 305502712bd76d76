"""Realism statistics of a simulated town, and the effects the ablation will measure.

``traffic_statistics(log)``: speed, acceleration and step length per agent kind, and how well
headings follow motion. ``pedestrian_surfaces(log, world, features)``: where walkers walk.
``scene_effects(scene)``: on one scenario, the share of pedestrians' future positions on
ground that LiDAR shows as walkable (sidewalks, footpaths, plazas) but the map does not.
``red_light_entries(log, table, features)``: vehicles entering a junction against a red.
``lane_changes(log)``: lane changes per passage on roads with works, and elsewhere.

Taught in notebook 02 (``notebooks/02_sample_town.ipynb``).

Deviations from the paper: none (data checks).
"""
from __future__ import annotations

import numpy as np
from matplotlib.path import Path as PolyPath

from mgtr_ref.scenario import Crosswalk, LidarClass, ObjectType
from mgtr_ref.town.traffic import STEP, TrafficLog

WALKING = (LidarClass.SIDEWALK, LidarClass.WALKABLE, LidarClass.CURB)


def _kind_mask(log: TrafficLog, kind: str) -> np.ndarray:
    return np.array([k == kind and a not in log.parked for k, a in zip(log.kinds, log.agent_ids,
                                                                       strict=True)])


def traffic_statistics(log: TrafficLog) -> dict:
    """Per kind: speed p50/p99/max (m/s), |acceleration| p99/max (m/s²), longest step (m)."""
    out = {}
    for kind in sorted(set(log.kinds)):
        m = _kind_mask(log, kind)
        s, v = log.states[m], log.valid[m]
        both = v[:, 1:] & v[:, :-1]
        speed = np.hypot(s[..., 7], s[..., 8])
        accel = np.abs(np.diff(speed, axis=1)) / STEP
        step = np.linalg.norm(np.diff(s[..., :2], axis=1), axis=-1)
        moving = both & (speed[:, 1:] > 2.0)
        d = np.diff(s[..., :2], axis=1)[moving]
        off = np.abs((np.arctan2(d[:, 1], d[:, 0]) - s[:, 1:, 6][moving] + np.pi)
                     % (2 * np.pi) - np.pi)
        out[kind] = {"agents": int(m.sum()),
                     "speed_p50": float(np.percentile(speed[v], 50)),
                     "speed_p99": float(np.percentile(speed[v], 99)),
                     "speed_max": float(speed[v].max()),
                     "accel_p99": float(np.percentile(accel[both], 99)),
                     "accel_max": float(accel[both].max()), "step_max": float(step[both].max()),
                     "heading_error_p99_deg": float(np.degrees(np.percentile(off, 99)))
                     if len(off) else 0.0}
    return out


def pedestrian_surfaces(log: TrafficLog, world, features) -> dict:
    """Shares of walker positions on sidewalks/footpaths/plazas, on crosswalks, elsewhere."""
    m = _kind_mask(log, "walker")
    xy = log.states[m][log.valid[m]][:, :2]
    ground = world.ground_class(xy)
    on_walk = np.isin(ground, WALKING)
    crossing = np.zeros(len(xy), bool)
    for f in features:
        if isinstance(f, Crosswalk):
            crossing |= PolyPath(f.polygon[:, :2]).contains_points(xy, radius=1.0)
    return {"positions": int(len(xy)), "walkable_ground": float(on_walk.mean()),
            "crosswalk": float((crossing & ~on_walk).mean()),
            "elsewhere": float((~on_walk & ~crossing).mean())}


def on_unmapped_walkable(scene, xy: np.ndarray, near: float = 1.0) -> np.ndarray:
    """(P,) bool: positions ``xy`` (P, 2) on walkable ground that the scene's LiDAR sweep shows
    (a sidewalk, walkable or curb point within ``near`` m) and its map does not (outside every
    crosswalk polygon, grown by ``near``: the only walkable ground a WOMD map draws)."""
    from scipy.spatial import cKDTree

    if scene.lidar is None or not len(xy):
        return np.zeros(len(xy), bool)
    walk = scene.lidar.points_world()[np.isin(scene.lidar.labels, WALKING), :2]
    if not len(walk):
        return np.zeros(len(xy), bool)
    visible = cKDTree(walk).query(xy, distance_upper_bound=near)[0] < np.inf
    mapped = np.zeros(len(xy), bool)
    for f in scene.map_features:
        if isinstance(f, Crosswalk):
            mapped |= PolyPath(f.polygon[:, :2]).contains_points(xy, radius=near)
    return visible & ~mapped


def scene_effects(scene) -> dict:
    """Share of pedestrians' future positions on LiDAR-visible walkable ground off the map."""
    t = scene.tracks
    peds = t.object_types == ObjectType.PEDESTRIAN
    future = t.states[peds, scene.current_time_index + 1:, :2][t.valid[peds,
                                                                   scene.current_time_index + 1:]]
    share = float(on_unmapped_walkable(scene, future).mean()) if len(future) else 0.0
    return {"pedestrian_future_positions": int(len(future)),
            "on_visible_unmapped_walkable": share}


def red_light_entries(log: TrafficLog, table, features) -> dict:
    """Vehicles entering a junction lane against a red shown for at least 2 s, against all
    vehicle entries (a vehicle is *entering* while within 1 m of the lane's first 3 m)."""
    from scipy.spatial import cKDTree

    polylines = {f.id: f.polyline[:7, :2] for f in features if hasattr(f, "interpolating")}
    m = np.array([k in ("car", "truck", "bus") for k in log.kinds])
    s, v = log.states[m], log.valid[m]
    entries = violations = 0
    lag = round(2.0 / STEP)
    for tls, links in table.links.items():
        states = log.signals.get(tls, [])
        for index, (lane_id, _) in links.items():
            red = np.array([len(x) > index and x[index] in "rR" for x in states])
            long_red = red & np.r_[np.zeros(lag, bool), red[:-lag]] if len(red) > lag else red
            tree = cKDTree(polylines[lane_id])
            d = tree.query(s[..., :2].reshape(-1, 2))[0].reshape(v.shape)    # (A, S)
            inside = v & (d < 1.0) & (np.hypot(s[..., 7], s[..., 8]) > 1.0)
            first = inside & ~np.c_[np.zeros((len(s), 1), bool), inside[:, :-1]]  # entering
            entries += int(first.sum())
            violations += int((first & long_red[None, : first.shape[1]]).sum())
    return {"junction_entries_at_signals": entries,
            "entries_against_red": violations}


def lane_changes(log: TrafficLog) -> dict:
    """Lane changes per vehicle passage on roads with a lane closed by works, and elsewhere
    (multi-lane roads only; a change is a new SUMO lane index on the same road)."""
    works = {lane.rsplit("_", 1)[0] for lane in log.closed_lanes}
    m = np.array([k in ("car", "truck", "bus") and a not in log.parked
                  for k, a in zip(log.kinds, log.agent_ids, strict=True)])
    road, lane = log.road_index[m], log.lane_index[m]
    same = (road[:, 1:] == road[:, :-1]) & (road[:, 1:] >= 0)
    change = same & (lane[:, 1:] != lane[:, :-1])                         # (A, S-1)
    entered = (road[:, 1:] != road[:, :-1]) & (road[:, 1:] >= 0)          # new passages
    on_works = np.isin(road[:, 1:], [log.roads.index(r) for r in works if r in log.roads])
    used = {}
    for r, ln in zip(road[road >= 0], lane[road >= 0], strict=True):  # lanes vehicles use
        used.setdefault(int(r), set()).add(int(ln))
    multi = np.isin(road[:, 1:], [r for r, lanes in used.items() if len(lanes) >= 2])
    out = {}
    for name, where in (("works", on_works), ("elsewhere", ~on_works & multi)):
        passages = int((entered & where).sum())
        out[f"passages_{name}"] = passages
        out[f"changes_per_passage_{name}"] = float((change & where).sum() / max(passages, 1))
    return out
