"""Realism statistics of a simulated town, and the effects the ablation will measure.

``traffic_statistics(log)``: speed, acceleration and step length per agent kind, and how well
headings follow motion. ``pedestrian_surfaces(log, world, features)``: where walkers walk.
``scene_effects(scene)``: on one scenario, the share of pedestrians' future positions on
ground that LiDAR shows as walkable (sidewalks, footpaths, plazas) but the map does not.
``red_light_entries(log, table, features)``: vehicles entering a junction against a red.
``lane_changes(log)``: lane changes per passage on roads with works, and elsewhere.

``lidar_dependence(scenes)``: the LiDAR-dependence figure, per type, the share of targets that
constant velocity misses at 8 s (``cv_misses``, Waymo's miss box) and whose true future
follows structure only the LiDAR shows (``lidar_explains``: off the map on ground or beside
objects the sweep shows, or past works the map still draws as open). It says how much a town
gives the LiDAR step to explain (``book/town_lab.md``).

Taught in notebook 02 (``notebooks/02_sample_town.ipynb``).

Deviations from the paper: none (data checks).
"""
from __future__ import annotations

from collections import Counter

import numpy as np
from matplotlib.path import Path as PolyPath

from mgtr_ref.scenario import (STATE_HEADING, STATE_VELOCITY, STATE_XY, Crosswalk, LidarClass,
                               ObjectType)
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


# --- How much the futures depend on what only the LiDAR shows (issue: a town where LiDAR matters)

MAP_NEAR = {ObjectType.VEHICLE: 2.5, ObjectType.PEDESTRIAN: 3.0, ObjectType.CYCLIST: 3.0}
OFF_MAP_SHARE = 0.3       # of a future's positions, to call the future "off the map"
SEEN_NEAR = 1.5           # m: a LiDAR ground point this close shows the ground a position is on
OBSTACLE_NEAR = 2.5       # m: a cone this close to a path stands in its way
OBSTACLES = (LidarClass.CONSTRUCTION_CONE,)          # structure a WOMD map never draws
GROUND_FOR = {ObjectType.VEHICLE: (LidarClass.ROAD, LidarClass.LANE_MARKER,
                                   LidarClass.OTHER_GROUND),
              ObjectType.PEDESTRIAN: WALKING, ObjectType.CYCLIST: (*WALKING, LidarClass.ROAD)}
# Objects that line a path off the map (park trees, hedges, lamp posts): beyond ~30 m a roof
# LiDAR's rings miss most ground, but these stand up into its beams.
PATH_SIDE = (LidarClass.TREE_TRUNK, LidarClass.VEGETATION, LidarClass.POLE)
PATH_SIDE_NEAR = 3.0      # m


def _dense_points(polyline: np.ndarray, spacing: float = 1.0) -> np.ndarray:
    """(N, 2) -> the polyline's points at most ``spacing`` m apart."""
    pts = np.asarray(polyline, np.float64)[:, :2]
    if len(pts) < 2:
        return pts
    pieces = np.maximum(np.ceil(np.linalg.norm(np.diff(pts, axis=0), axis=1) / spacing), 1)
    return np.concatenate([np.linspace(a, b, int(n), endpoint=False)
                           for a, b, n in zip(pts[:-1], pts[1:], pieces, strict=True)]
                          + [pts[-1:]])


def map_points(scene, lanes_only: bool = False) -> np.ndarray:
    """(M, 2) points every metre along the scene's map features (closed polygons included);
    ``lanes_only``: only the lane centres (what routes a vehicle)."""
    from mgtr_ref.scenario import LaneCenter, feature_points

    parts = []
    for f in scene.map_features:
        if lanes_only and not isinstance(f, LaneCenter):
            continue
        pts = feature_points(f)[:, :2]
        if hasattr(f, "polygon"):
            pts = np.r_[pts, pts[:1]]
        parts.append(_dense_points(pts))
    return np.concatenate(parts) if parts else np.zeros((0, 2))


def cv_misses(scene, track: int, config=None) -> bool:
    """Whether the single constant-velocity prediction of ``track`` misses at 8 s by the
    Waymo definition: outside the lateral / longitudinal box of the 8 s horizon (3.0 m,
    6.0 m) around the true position, in the true heading's frame, scaled by the current speed
    (0.5 below 1.4 m/s, 1 above 11 m/s, linear between). A track not valid at 8 s is no miss."""
    from mgtr_ref.metrics.config import CHALLENGE
    from mgtr_ref.metrics.motion_metrics import _speed_scale

    config = config or CHALLENGE
    now, end = scene.current_time_index, scene.current_time_index + config.track_future_samples
    s, v = scene.tracks.states[track], scene.tracks.valid[track]
    if not (v[now] and v[end]):
        return False
    velocity = s[now, STATE_VELOCITY]                                     # (2,)
    error = s[now, STATE_XY] + velocity * config.track_future_samples * 0.1 - s[end, STATE_XY]
    c, n = np.cos(s[end, STATE_HEADING]), np.sin(s[end, STATE_HEADING])
    lon, lat = error[0] * c + error[1] * n, -error[0] * n + error[1] * c
    scale = float(_speed_scale(np.array([np.hypot(*velocity)]), config)[0])
    return bool(abs(lat) > config.lateral_miss_thresholds[-1] * scale
                or abs(lon) > config.longitudinal_miss_thresholds[-1] * scale)


def lidar_explains(scene, track: int, trees: dict | None = None) -> str | None:
    """Why the true future of ``track`` follows structure that only the LiDAR shows, or
    ``None``:

    * ``"off_map"``: at least ``OFF_MAP_SHARE`` of its future positions lie farther than
      ``MAP_NEAR`` m from every map feature and outside its areas (vehicles: farther from
      every lane centre), and the sweep
      shows at least half of those: ground of a class the agent uses (``GROUND_FOR``) within
      ``SEEN_NEAR`` m, or (pedestrians and cyclists) trees, hedges or posts lining the way
      within ``PATH_SIDE_NEAR`` m: a park path, a plaza, a driveway, a car park;
    * ``"obstacle"`` (vehicles and cyclists): a construction cone or barrier the sweep sees
      stands within ``OBSTACLE_NEAR`` m of its constant-velocity path or of its true path over
      8 s (works the map still shows as an open lane).

    ``trees``: KD-trees of the scene reused across its tracks (``scene_trees``)."""
    trees = trees or scene_trees(scene)
    now = scene.current_time_index
    s, v = scene.tracks.states[track], scene.tracks.valid[track]
    kind = int(scene.tracks.object_types[track])
    future = s[now + 1:, STATE_XY][v[now + 1:]]                          # (F, 2)
    if not len(future) or kind not in MAP_NEAR:
        return None
    mapped = trees["lanes"] if kind == ObjectType.VEHICLE else trees["map"]
    far = (mapped.query(future)[0] > MAP_NEAR[kind]) if mapped is not None else \
        np.ones(len(future), bool)
    if kind != ObjectType.VEHICLE:                   # inside a crosswalk is on the map too
        for polygon in trees["areas"]:
            far &= ~polygon.contains_points(future)
    if far.mean() >= OFF_MAP_SHARE:
        seen = np.zeros(far.sum(), bool)
        ground, side = trees["ground"].get(kind), trees["path_side"]
        if ground is not None:
            seen |= ground.query(future[far], distance_upper_bound=SEEN_NEAR)[0] < np.inf
        if side is not None and kind != ObjectType.VEHICLE:
            seen |= side.query(future[far], distance_upper_bound=PATH_SIDE_NEAR)[0] < np.inf
        if seen.mean() >= 0.5:
            return "off_map"
    cones = trees["obstacles"]
    if cones is not None and kind != ObjectType.PEDESTRIAN:          # cones route road users
        t = np.arange(1, 81)[:, None] * 0.1
        straight = s[now, STATE_XY] + s[now, STATE_VELOCITY] * t          # (80, 2)
        paths = np.r_[straight, future]                                   # (80 + F, 2)
        if (cones.query(paths, distance_upper_bound=OBSTACLE_NEAR)[0] < np.inf).any():
            return "obstacle"
    return None


def scene_trees(scene) -> dict:
    """KD-trees of one scene: its map points, lane centres, LiDAR ground points per agent
    type, obstacle points and path-side objects (``None`` where there are none), and its map
    areas (crosswalks, speed bumps, driveways) as polygons."""
    from scipy.spatial import cKDTree

    def tree(points):
        return cKDTree(points) if len(points) else None

    out = {"map": tree(map_points(scene)), "lanes": tree(map_points(scene, lanes_only=True)),
           "areas": [PolyPath(f.polygon[:, :2]) for f in scene.map_features
                     if hasattr(f, "polygon")],
           "ground": {}, "obstacles": None, "path_side": None}
    if scene.lidar is not None:
        xy, labels = scene.lidar.points_world()[:, :2], scene.lidar.labels
        out["ground"] = {k: tree(xy[np.isin(labels, classes)]) for k, classes in
                         GROUND_FOR.items()}
        out["obstacles"] = tree(xy[np.isin(labels, OBSTACLES)])
        out["path_side"] = tree(xy[np.isin(labels, PATH_SIDE)])
    return out


def lidar_dependence(scenes) -> dict:
    """Per type (and ``ALL``): targets, the share constant velocity misses at 8 s, and the
    *LiDAR-dependence share*: targets that constant velocity misses and whose true future
    follows LiDAR-only structure (``lidar_explains``), with the count of each reason."""
    rows = []
    for scene in scenes:
        trees = scene_trees(scene)
        for required in scene.tracks_to_predict:
            k = required.track_index
            miss = cv_misses(scene, k)
            rows.append((int(scene.tracks.object_types[k]), miss,
                         lidar_explains(scene, k, trees) if miss else None))
    out = {}
    names = {ObjectType.VEHICLE: "VEHICLE", ObjectType.PEDESTRIAN: "PEDESTRIAN",
             ObjectType.CYCLIST: "CYCLIST"}
    for key, members in [("ALL", rows)] + [(name, [r for r in rows if r[0] == t])
                                           for t, name in names.items()]:
        n = len(members)
        reasons = Counter(r[2] for r in members if r[2])
        out[key] = {"targets": n,
                    "cv_miss": sum(r[1] for r in members) / max(n, 1),
                    "lidar_dependent": sum(reasons.values()) / max(n, 1),
                    **{f"reason_{name}": count for name, count in sorted(reasons.items())}}
    return out
