"""Depth camera and lidar: points on surfaces, inside the field of view and range, none on the floor."""

import math

import numpy as np
import pytest

from bevnav.sim.scenario import load_scenario
from bevnav.sim.sensors import D435, VLP16, Sensor


def box_sdf3(p, b):
    c, s = math.cos(b[2]), math.sin(b[2])
    dx, dy = p[..., 0] - b[0], p[..., 1] - b[1]
    hz, zc = (b[6] - b[5]) / 2, (b[6] + b[5]) / 2
    q = np.stack([np.abs(dx * c + dy * s) - b[3], np.abs(-dx * s + dy * c) - b[4], np.abs(p[..., 2] - zc) - hz], -1)
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)


def cyl_sdf3(p, cy):
    hz, zc = (cy[4] - cy[3]) / 2, (cy[4] + cy[3]) / 2
    q = np.stack([np.hypot(p[..., 0] - cy[0], p[..., 1] - cy[1]) - cy[2], np.abs(p[..., 2] - zc) - hz], -1)
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)


def lobby_views(sensor_cfg, poses):
    sc = load_scenario("lobby")
    E = len(poses)
    boxes = np.repeat(sc.boxes[None], E, 0)
    cyls = np.zeros((E, 2, 5))
    cyls[:, 0] = [6.0, 3.0, 0.35, 0.0, 1.7]  # a pedestrian-like cylinder
    cyls[:, 1] = [4.0, 5.0, 0.2, 0.5, 0.9]  # a floating one
    sensor = Sensor(sensor_cfg)
    pts, depth = sensor.observe(np.asarray(poses, float), boxes, np.full(E, len(sc.boxes)), cyls, np.full(E, 2),
                                np.arange(E), depth_image=True)
    return sc, boxes[0], cyls[0], pts, depth


POSES = [[2.0, 2.0, 0.4], [3.0, 3.0, 0.9], [15.0, 12.0, -2.0], [28.0, 5.0, 2.8]]


def to_world(pose, pts):
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.column_stack([pose[0] + c * pts[:, 0] - s * pts[:, 1], pose[1] + s * pts[:, 0] + c * pts[:, 1], pts[:, 2]])


@pytest.mark.parametrize("cfg", [D435.with_(noise_std=0.0), VLP16.with_(noise_std=0.0)], ids=["d435", "vlp16"])
def test_points_lie_on_prism_surfaces(cfg):
    sc, boxes, cyls, pts, _ = lobby_views(cfg, POSES)
    for pose, p in zip(POSES, pts):
        w = to_world(pose, p.astype(np.float64))
        d = np.min([np.abs(box_sdf3(w, b)) for b in boxes] + [np.abs(cyl_sdf3(w, c)) for c in cyls], axis=0)
        assert np.all(d < 2e-3), d.max()  # float32 output, metres


def test_camera_points_inside_fov_and_range_and_off_the_floor():
    _, _, _, pts, _ = lobby_views(D435, POSES)
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2] - D435.mount[2]
    assert np.all(pts[..., 2] >= D435.floor_z)
    assert np.all(x >= D435.min_range - 0.05) and np.all(x <= D435.max_range + 0.05)  # depth = x for a camera
    assert np.all(np.abs(y) <= x * math.tan(D435.hfov / 2) + 1e-3)
    assert np.all(np.abs(z) <= x * math.tan(D435.vfov / 2) + 1e-3)
    assert pts.shape == (4, 1024, 3) and pts.dtype == np.float32


def test_lidar_points_inside_its_beams_and_front_half():
    _, _, _, pts, _ = lobby_views(VLP16, POSES)
    rng = np.linalg.norm(pts - np.array(VLP16.mount, np.float32), axis=-1)
    elev = np.arcsin((pts[..., 2] - VLP16.mount[2]) / rng)
    assert np.all(np.abs(elev) <= VLP16.vfov / 2 + 0.01)
    assert np.all(pts[..., 0] >= -1e-3)  # front 180 degrees only
    assert np.all((rng >= VLP16.min_range - 0.05) & (rng <= VLP16.max_range + 0.05))


def test_depth_image_matches_the_cloud_geometry():
    sc, _, _, pts, depth = lobby_views(D435, POSES[:1])
    assert depth.shape == (1, D435.rows, D435.columns) and depth.dtype == np.float32
    valid = depth[0] > 0
    assert valid.mean() > 0.5
    assert np.all(depth[0][valid] >= D435.min_range - 0.05) and np.all(depth[0][valid] <= D435.max_range + 0.05)
    # lower half of the image sees the floor nearby: depths there are shorter than at the top
    assert np.median(depth[0, -5:][valid[-5:]]) < np.median(depth[0, :5][valid[:5]])


def test_no_returns_gives_all_zero_rows_and_few_returns_repeat():
    s = Sensor(D435.with_(max_range=0.31, min_range=0.3))  # nothing can be seen
    pts, _ = s.observe(np.zeros((1, 3)), np.zeros((1, 0, 7)), np.array([0]), np.zeros((1, 0, 5)), np.array([0]),
                       np.array([0]))
    assert np.all(pts == 0)
    wall = np.array([[[2.0, 0.0, 0.0, 0.05, 0.05, 0.0, 2.0]]])  # a thin post: a handful of returns
    s = Sensor(D435)
    pts, _ = s.observe(np.zeros((1, 3)), wall, np.array([1]), np.zeros((1, 0, 5)), np.array([0]), np.array([1]))
    uniq = np.unique(np.round(pts[0], 5), axis=0)
    assert 1 < len(uniq) < 1024 and np.all(np.abs(pts[0, :, 0] - 1.95) < 0.1)


def test_sensor_noise_is_reproducible_per_seed():
    a = lobby_views(D435, POSES[:2])[3]
    b = lobby_views(D435, POSES[:2])[3]
    np.testing.assert_array_equal(a, b)
