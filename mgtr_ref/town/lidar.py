"""A spinning roof LiDAR on the self-driving car, ray cast against the town's 3-D world.

Like Waymo's top LiDAR, but smaller by default: ``beams`` lasers spread evenly in elevation
from -18° to +2°, ``azimuth_steps`` firings per turn, 75 m range, mounted 0.3 m above the roof.
Each ray returns its **first hit** (physical occlusion) among

* every agent as a 3-D box (cars, trucks, buses, pedestrians; a cyclist is a bicycle box with
  a rider box on top), except the self-driving car itself;
* the static boxes of the world (buildings, trees, hedges, poles, signs, traffic lights,
  cones and barriers);
* the ground: road level (road, lane markers) or 0.15 m higher (sidewalks, kerbs, walkable
  areas); a ray that reaches road level inside a raised area has hit a kerb's face.

Range noise is Gaussian (2 cm); intensity depends on the class (lane markers and signs are
bright). Points are returned in the sensor frame, with the pose and the range-image layout
(WOMD's top-laser conventions), as a ``LidarSweep``.

Taught in notebook 02 (``notebooks/02_sample_town.ipynb``).

Deviations from the paper: simulated sweeps with true labels (``book/deviations.md``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mgtr_ref.io.womd_lidar import NOT_IN_NO_LABEL_ZONE, quantised_pose, quantised_range_image
from mgtr_ref.scenario import (LidarClass, LidarSweep, ObjectType, RangeImageGeometry,
                               sweep_from_range_image)
from mgtr_ref.town.world import KERB_HEIGHT, RAISED, Boxes, World

# Mean return intensity per class (0-1), for realism in pictures and features.
_INTENSITY = np.full(23, 0.2)
_INTENSITY[[LidarClass.LANE_MARKER, LidarClass.SIGN]] = 0.85
_INTENSITY[[LidarClass.ROAD, LidarClass.CURB]] = [0.12, 0.3]
_INTENSITY[[LidarClass.CAR, LidarClass.TRUCK, LidarClass.BUS]] = 0.45
_INTENSITY[[LidarClass.VEGETATION, LidarClass.CONSTRUCTION_CONE]] = [0.3, 0.7]


@dataclass(frozen=True)
class LidarSpec:
    """The simulated roof LiDAR."""

    beams: int = 32                 # lasers (Waymo's top LiDAR: 64)
    min_elevation: float = -18.0    # degrees
    max_elevation: float = 2.0      # degrees
    azimuth_steps: int = 1024       # firings per revolution
    max_range: float = 75.0         # m
    mount_height: float = 0.3       # m above the roof
    range_noise: float = 0.02       # m, standard deviation


def agent_boxes(states: np.ndarray, types: np.ndarray, skip: int) -> Boxes:
    """(A, 9) states at one step (valid agents only) -> boxes with Waymo classes."""
    rows = []
    for a, (s, t) in enumerate(zip(states, types, strict=True)):
        if a == skip:
            continue
        x, y, z, length, width, height, heading = s[:7]
        bottom = z - height / 2
        if t == ObjectType.CYCLIST:
            rows.append(([x, y, bottom, length, width, 1.0, heading], LidarClass.BICYCLE))
            rows.append(([x, y, bottom + 0.9, 0.6, width, height - 0.9, heading],
                         LidarClass.BICYCLIST))
            continue
        label = {ObjectType.PEDESTRIAN: LidarClass.PEDESTRIAN}.get(int(t), LidarClass.CAR)
        if t == ObjectType.VEHICLE and length > 10.5:
            label = LidarClass.BUS
        elif t == ObjectType.VEHICLE and length > 6.0:
            label = LidarClass.TRUCK
        rows.append(([x, y, bottom, length, width, height, heading], label))
    if not rows:
        return Boxes(np.zeros((0, 7)), np.zeros(0, np.uint8))
    return Boxes(np.array([r[0] for r in rows], np.float64), np.array([r[1] for r in rows],
                                                                       np.uint8))


def sensor_geometry(spec: LidarSpec, pose_xy=(0.0, 0.0), heading: float = 0.0,
                    roof: float = 0.0) -> RangeImageGeometry:
    """The range image the sensor fills, on a car at ``pose_xy`` facing ``heading``.

    The rays are the pixels of a WOMD top-laser range image: one row per beam (the top row the
    highest), one column per firing, at WOMD's column azimuths (``RangeImageGeometry``), so a
    sweep is stored in WOMD-LiDAR's field 12 without resampling. The vehicle frame has its
    origin on the ground under the car's centre (quantised as a WOMD pixel pose stores it);
    the sensor sits ``roof + mount_height`` above it, facing forward."""
    c, s = np.cos(heading), np.sin(heading)
    frame = np.eye(4)
    frame[:2, :2] = [[c, -s], [s, c]]
    frame[:2, 3] = pose_xy
    extrinsic = np.eye(4)
    extrinsic[2, 3] = roof + spec.mount_height
    inclinations = np.deg2rad(np.linspace(spec.min_elevation, spec.max_elevation, spec.beams))
    return RangeImageGeometry(inclinations, spec.azimuth_steps, extrinsic,
                              quantised_pose(frame))


def ray_directions(spec: LidarSpec) -> np.ndarray:
    """(R, 3) unit directions in the sensor frame (x forward, z up), row-major over the
    range image (R = beams x azimuth_steps)."""
    return sensor_geometry(spec).directions().reshape(-1, 3)


def _slab(origin: np.ndarray, dirs: np.ndarray, params: np.ndarray) -> np.ndarray:
    """(r,) rays x (m,) boxes -> (r, m) distance of the entry hit (inf where none)."""
    c, s = np.cos(params[:, 6]), np.sin(params[:, 6])
    rel = origin[None, :2] - params[:, :2]                                # (m, 2)
    o = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1],
                  origin[2] - (params[:, 2] + params[:, 5] / 2)], 1)      # (m, 3) local origin
    half = params[:, 3:6] / 2
    dl = np.stack([c * dirs[:, None, 0] + s * dirs[:, None, 1],
                   -s * dirs[:, None, 0] + c * dirs[:, None, 1],
                   np.broadcast_to(dirs[:, None, 2], (len(dirs), len(params)))], -1)  # (r, m, 3)
    dl = np.where(np.abs(dl) < 1e-12, 1e-12, dl)                          # no 0/0
    t1, t2 = (-half - o) / dl, (half - o) / dl
    near = np.minimum(t1, t2).max(-1)
    far = np.maximum(t1, t2).min(-1)
    return np.where((far >= near) & (near > 0), near, np.inf)


def _box_spans(origin: np.ndarray, params: np.ndarray):
    """Azimuth centre and half-span (rad) of each box seen from ``origin``."""
    c, s = np.cos(params[:, 6]), np.sin(params[:, 6])
    corners = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) / 2          # (4, 2)
    dx = corners[:, 0, None] * params[:, 3] * c - corners[:, 1, None] * params[:, 4] * s
    dy = corners[:, 0, None] * params[:, 3] * s + corners[:, 1, None] * params[:, 4] * c
    px, py = params[:, 0] - origin[0], params[:, 1] - origin[1]
    centre = np.arctan2(py, px)                                           # (m,)
    ang = np.arctan2(py + dy, px + dx)                                    # (4, m)
    span = np.abs((ang - centre + np.pi) % (2 * np.pi) - np.pi).max(0)
    inside = np.hypot(px, py) <= np.hypot(params[:, 3], params[:, 4])     # may surround us
    return centre, np.where(inside, np.pi, span)


def hit_boxes(origin: np.ndarray, dirs: np.ndarray, boxes: Boxes, sectors: int = 64):
    """Nearest box hit of each ray (slab test in each box's frame): (R,) distance, (R,) class.

    Rays are grouped into azimuth sectors; each sector tests only the boxes whose azimuth span
    overlaps it, which keeps the work near O(R · boxes per sector)."""
    best = np.full(len(dirs), np.inf)
    label = np.zeros(len(dirs), np.uint8)
    if not len(boxes.labels):
        return best, label
    centre, span = _box_spans(origin, boxes.params)
    azimuth = np.arctan2(dirs[:, 1], dirs[:, 0])
    sector = ((azimuth + np.pi) / (2 * np.pi) * sectors).astype(int) % sectors
    width = np.pi / sectors
    for k in range(sectors):  # azimuth sectors
        rays = np.flatnonzero(sector == k)
        mid = -np.pi + (k + 0.5) * 2 * width
        overlap = np.abs((centre - mid + np.pi) % (2 * np.pi) - np.pi) <= span + width
        if not len(rays) or not overlap.any():
            continue
        dist = _slab(origin, dirs[rays], boxes.params[overlap])           # (r, m)
        j = dist.argmin(1)
        best[rays] = dist[np.arange(len(rays)), j]
        label[rays] = boxes.labels[overlap][j]
    return best, label


def hit_ground(origin: np.ndarray, dirs: np.ndarray, world: World):
    """First ground hit of each ray: (R,) distance (inf if it never comes down), (R,) class."""
    down = dirs[:, 2] < -1e-6
    with np.errstate(divide="ignore"):
        t_raised = np.where(down, (KERB_HEIGHT - origin[2]) / dirs[:, 2], np.inf)
        t_road = np.where(down, -origin[2] / dirs[:, 2], np.inf)
    raised_xy = origin[:2] + t_raised[:, None].clip(max=1e4) * dirs[:, :2]
    road_xy = origin[:2] + t_road[:, None].clip(max=1e4) * dirs[:, :2]
    raised_class = world.ground_class(raised_xy)
    road_class = world.ground_class(road_xy)
    on_raised = np.isin(raised_class, RAISED)
    kerb_face = ~on_raised & np.isin(road_class, RAISED)
    dist = np.where(on_raised, t_raised, t_road)
    label = np.where(on_raised, raised_class, np.where(kerb_face, LidarClass.CURB, road_class))
    return np.where(down, dist, np.inf), label.astype(np.uint8)


def sense(world: World, agents: Boxes, pose_xy: np.ndarray, heading: float, roof: float,
          spec: LidarSpec, rng, time_index: int = 10) -> LidarSweep:
    """One sweep from a sensor on a car at ``pose_xy``, facing ``heading``, with its roof
    ``roof`` m above the ground. Ranges and intensities are quantised as WOMD-LiDAR stores
    them (``mgtr_ref.io.womd_lidar``), so the sweep equals its stored copy bit for bit."""
    geometry = sensor_geometry(spec, pose_xy, heading, roof)
    sensor_to_world = geometry.sensor_to_world
    origin = sensor_to_world[:3, 3]
    sensor_dirs = geometry.directions().reshape(-1, 3)                   # (R, 3) row-major
    dirs = sensor_dirs @ sensor_to_world[:3, :3].T                       # (R, 3) world frame
    boxes = Boxes.concat([world.boxes, agents])
    reach = spec.max_range + np.hypot(boxes.params[:, 3], boxes.params[:, 4])
    near = np.hypot(*(boxes.params[:, :2] - origin[:2]).T) <= reach
    box_t, box_label = hit_boxes(origin, dirs, Boxes(boxes.params[near], boxes.labels[near]))
    ground_t, ground_label = hit_ground(origin, dirs, world)
    use_box = box_t < ground_t
    dist = np.where(use_box, box_t, ground_t)
    label = np.where(use_box, box_label, ground_label).astype(np.uint8)
    keep = dist <= spec.max_range
    image = np.zeros((len(dist), 4))                                     # WOMD's 4 channels
    image[keep, 0] = dist[keep] + rng.normal(0, spec.range_noise, int(keep.sum()))
    image[keep, 1] = np.clip(_INTENSITY[label[keep]] + rng.normal(0, 0.05, int(keep.sum())),
                             0, 1)
    image[keep, 3] = NOT_IN_NO_LABEL_ZONE
    image = quantised_range_image(image.reshape(geometry.height, geometry.width, 4))
    labels = label.reshape(geometry.height, geometry.width)[image[..., 0] > 0]
    return sweep_from_range_image(image, geometry, labels, time_index)
