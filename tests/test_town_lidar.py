"""The simulated roof LiDAR: ray-box and ground hits, occlusion, labels on their surfaces."""
import numpy as np

from mgtr_ref.io.womd_lidar import RANGE_IMAGE_PRECISION
from mgtr_ref.scenario import LidarClass, ObjectType
from mgtr_ref.town.lidar import LidarSpec, agent_boxes, hit_boxes, sense
from mgtr_ref.town.world import CELL, KERB_HEIGHT, Boxes, World

SPEC = LidarSpec(beams=16, azimuth_steps=360, range_noise=0.0)


def flat_world() -> World:
    """100 m x 100 m of road around the origin, with a raised sidewalk strip at y in [8, 12]."""
    ground = np.full((500, 500), LidarClass.ROAD, np.uint8)
    origin = np.array([-50.0, -50.0])
    rows = ((np.array([8.0, 12.0]) - origin[1]) / CELL).astype(int)
    ground[rows[0]:rows[1]] = LidarClass.SIDEWALK
    return World(origin=origin, ground=ground, boxes=Boxes(np.zeros((0, 7)), np.zeros(0, np.uint8)))


def test_ray_box_distance_by_hand():
    box = Boxes(np.array([[10.0, 0.0, 0.0, 2.0, 2.0, 2.0, 0.3]]), np.array([LidarClass.CAR]))
    axis = Boxes(np.array([[10.0, 0.0, 0.0, 2.0, 2.0, 2.0, 0.0]]), np.array([LidarClass.CAR]))
    dirs = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    dist, label = hit_boxes(np.array([0.0, 0.0, 1.0]), dirs, axis)
    assert dist[0] == 9.0 and label[0] == LidarClass.CAR and np.isinf(dist[1:]).all()
    rotated, _ = hit_boxes(np.array([0.0, 0.0, 1.0]), dirs[:1], box)
    assert 8.5 < rotated[0] < 9.0                                         # a turned box is nearer


def test_points_lie_on_the_surfaces_they_are_labelled_with():
    world = flat_world()
    car = Boxes(np.array([[15.0, -3.0, 0.0, 4.5, 2.0, 1.5, 0.0]]), np.array([LidarClass.CAR]))
    sweep = sense(world, car, np.zeros(2), 0.0, 1.6, SPEC, np.random.default_rng(0))
    xyz = sweep.points_world()
    tol = RANGE_IMAGE_PRECISION[0] / 2 + 1e-6     # ranges are stored to 2^-10 m (WOMD-LiDAR)
    road = sweep.labels == LidarClass.ROAD
    side = sweep.labels == LidarClass.SIDEWALK
    assert road.sum() > 100 and side.sum() > 10
    np.testing.assert_allclose(xyz[road, 2], 0.0, atol=tol)
    np.testing.assert_allclose(xyz[side, 2], KERB_HEIGHT, atol=tol)
    assert ((xyz[side, 1] >= 8.0 - tol) & (xyz[side, 1] <= 12.0 + tol)).all()
    on_car = xyz[sweep.labels == LidarClass.CAR]
    assert len(on_car) > 5
    inside = ((np.abs(on_car[:, 0] - 15.0) <= 2.25 + tol)
              & (np.abs(on_car[:, 1] + 3.0) <= 1.0 + tol))
    assert inside.all() and (on_car[:, 2] <= 1.5 + tol).all()
    assert (np.linalg.norm(sweep.points[:, :3], axis=1) <= SPEC.max_range + tol).all()


def test_occlusion_first_hit_only():
    world = flat_world()
    front = [10.0, 0.0, 0.0, 1.0, 4.0, 3.0, 0.0]
    back = [20.0, 0.0, 0.0, 1.0, 2.0, 3.0, 0.0]                          # fully in the shadow
    boxes = Boxes(np.array([front, back]), np.array([LidarClass.BUILDING, LidarClass.POLE]))
    sweep = sense(world, boxes, np.zeros(2), 0.0, 1.6, SPEC, np.random.default_rng(0))
    assert (sweep.labels == LidarClass.BUILDING).sum() > 0
    assert (sweep.labels == LidarClass.POLE).sum() == 0


def test_agents_become_boxes_with_waymo_classes():
    states = np.zeros((4, 9))
    states[:, 3:6] = [[4.5, 2, 1.5], [12, 2.5, 3], [1.8, 0.6, 1.7], [0.5, 0.5, 1.8]]
    states[:, 2] = states[:, 5] / 2
    types = np.array([ObjectType.VEHICLE, ObjectType.VEHICLE, ObjectType.CYCLIST,
                      ObjectType.PEDESTRIAN])
    boxes = agent_boxes(states, types, skip=-1)
    assert boxes.labels.tolist() == [LidarClass.CAR, LidarClass.BUS, LidarClass.BICYCLE,
                                     LidarClass.BICYCLIST, LidarClass.PEDESTRIAN]
    np.testing.assert_allclose(boxes.params[:, 2], [0, 0, 0, 0.9, 0])    # bottoms on the ground


def test_sector_search_equals_testing_every_box():
    from mgtr_ref.town.lidar import _slab, ray_directions

    rng = np.random.default_rng(0)
    params = np.c_[rng.uniform(-40, 40, (300, 2)), np.zeros(300), rng.uniform(0.3, 12, (300, 2)),
                   rng.uniform(0.5, 8, 300), rng.uniform(-np.pi, np.pi, 300)]
    boxes = Boxes(params, rng.integers(1, 23, 300).astype(np.uint8))
    origin = np.array([0.5, -0.3, 1.9])
    dirs = ray_directions(LidarSpec(beams=8, azimuth_steps=500))
    dist, label = hit_boxes(origin, dirs, boxes)
    every = _slab(origin, dirs, params)
    np.testing.assert_array_equal(dist, every.min(1))
    hit = np.isfinite(dist)
    assert hit.mean() > 0.3
    np.testing.assert_array_equal(label[hit], boxes.labels[every.argmin(1)][hit])
