"""Ray casts and distances against prisms: exact kernels vs brute-force references."""

import math

import numpy as np
import pytest

from bevnav.sim.geometry import box_sdf, brute_force_cast, cast_rays, clearance


def random_scene(rng, n_boxes=6, n_cyls=3):
    boxes = np.column_stack([
        rng.uniform(1, 8, n_boxes), rng.uniform(-4, 4, n_boxes), rng.uniform(-math.pi, math.pi, n_boxes),
        rng.uniform(0.05, 1.0, n_boxes), rng.uniform(0.05, 1.0, n_boxes),
    ])
    z0 = rng.choice([0.0, 0.0, 0.5, 1.0], n_boxes)  # some prisms float (table tops, signs)
    boxes = np.column_stack([boxes, z0, z0 + rng.uniform(0.1, 2.0, n_boxes)])
    cz0 = rng.choice([0.0, 0.3], n_cyls)
    cyls = np.column_stack([rng.uniform(1, 8, n_cyls), rng.uniform(-4, 4, n_cyls), rng.uniform(0.05, 0.5, n_cyls),
                            cz0, cz0 + rng.uniform(0.2, 2.0, n_cyls)])
    return boxes, cyls


@pytest.mark.parametrize("seed", range(5))
def test_ray_prism_hits_agree_with_brute_force_ray_march_within_1cm(seed):
    rng = np.random.default_rng(seed)
    boxes, cyls = random_scene(rng)
    h0 = rng.uniform(0.2, 1.0)
    az = rng.uniform(-1.2, 1.2, 64)
    slope = rng.uniform(-0.6, 0.6, (64, 4))
    t = cast_rays(np.zeros((1, 2)), np.zeros(1), h0, az, slope, 12.0, boxes[None], np.array([len(boxes)]),
                  cyls[None], np.array([len(cyls)]))[0]
    hits = 0
    for c in range(64):
        for r in range(4):
            ref = brute_force_cast(np.zeros(2), 0.0, h0, az[c], slope[c, r], boxes, cyls, step=0.002, max_t=12.0)
            if math.isinf(ref):
                assert math.isinf(t[c, r])
            else:
                hits += 1
                assert abs(t[c, r] - ref) < 0.01, (c, r, t[c, r], ref)
    assert hits > 100  # the scene is not empty: most rays hit a prism or the floor


def test_ray_passes_under_a_floating_prism_and_over_a_low_one():
    table_top = [3.0, 0.0, 0.0, 0.5, 0.5, 1.0, 1.05]
    low_box = [2.0, 0.0, 0.0, 0.2, 0.2, 0.0, 0.2]
    wall = [6.0, 0.0, 0.0, 0.1, 3.0, 0.0, 2.0]
    boxes = np.array([table_top, low_box, wall])[None]
    t = cast_rays(np.zeros((1, 2)), np.zeros(1), 0.5, np.zeros(1), np.zeros((1, 1)), 12.0, boxes, np.array([3]),
                  np.zeros((1, 0, 5)), np.array([0]))
    assert t[0, 0, 0] == pytest.approx(5.9)  # horizontal ray at 0.5 m: under the table, over the low box


def test_box_sdf_inside_outside_and_corner():
    assert box_sdf(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.5) == pytest.approx(-0.5)
    assert box_sdf(2.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.5) == pytest.approx(1.0)
    assert box_sdf(2.0, 1.5, 0.0, 0.0, 0.0, 1.0, 0.5) == pytest.approx(math.sqrt(2.0))
    # rotated 90 degrees: the long side now lies along y
    assert box_sdf(0.0, 1.5, 0.0, 0.0, math.pi / 2, 1.0, 0.5) == pytest.approx(0.5)


def test_clearance_ignores_prisms_above_the_robot():
    boxes = np.array([[[1.0, 0.0, 0.0, 0.2, 0.2, 1.0, 1.1], [3.0, 0.0, 0.0, 0.2, 0.2, 0.0, 1.0]]])
    d = clearance(np.zeros((1, 1, 2)), boxes, np.array([2]), np.zeros((1, 0, 5)), np.array([0]), 0.4)
    assert d[0, 0] == pytest.approx(2.8)


# ---------------------------------------------------------------------------------------------
# Rectangular robot footprint against prisms
# ---------------------------------------------------------------------------------------------
P3DX = np.array([-0.2661, 0.1761, -0.1906, 0.1906])


def _fp(pose, boxes=(), cyls=()):
    from bevnav.sim.geometry import footprint_clearance

    b = np.array(boxes, np.float64).reshape(1, -1, 7)
    c = np.array(cyls, np.float64).reshape(1, -1, 5)
    return footprint_clearance(np.array([pose], np.float64), P3DX, b, np.array([b.shape[1]]), c,
                               np.array([c.shape[1]]), 0.4)[0]


def test_footprint_clearance_by_hand():
    assert _fp((0, 0, 0), boxes=[(1.0, 0.0, 0.0, 0.1, 0.1, 0.0, 1.0)]) == pytest.approx(0.9 - 0.1761)  # ahead
    assert _fp((0, 0, math.pi / 2), boxes=[(0.0, 1.0, 0.0, 0.1, 0.1, 0.0, 1.0)]) == pytest.approx(0.9 - 0.1761)
    assert _fp((0, 0, 0), cyls=[(-0.045, 0.4, 0.05, 0.0, 1.0)]) == pytest.approx(0.4 - 0.1906 - 0.05)  # beside
    # a thin wall through the middle of the robot, no corner of either inside the other: overlap
    assert _fp((0, 0, 0), boxes=[(-0.045, 0.0, math.pi / 2, 1.0, 0.02, 0.0, 1.0)]) < 0
    assert _fp((0, 0, 0), boxes=[(0.0, 0.0, 0.0, 0.1, 0.1, 1.0, 2.0)]) == math.inf  # above the robot


def test_footprint_clearance_matches_dense_sampling():
    from bevnav.sim.geometry import box_sdf

    rng = np.random.default_rng(0)
    gx, gy = np.meshgrid(np.linspace(P3DX[0], P3DX[1], 45), np.linspace(P3DX[2], P3DX[3], 40))
    for _ in range(300):
        pose = (*rng.uniform(-1, 1, 2), rng.uniform(-math.pi, math.pi))
        box = (*rng.uniform(-1.5, 1.5, 2), rng.uniform(-math.pi, math.pi), *rng.uniform(0.02, 0.6, 2), 0.0, 1.0)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        px, py = pose[0] + gx * c - gy * s, pose[1] + gx * s + gy * c  # robot points in the world
        sd = np.vectorize(lambda x, y: box_sdf(x, y, *box[:5]))(px, py)
        got = _fp(pose, boxes=[box])
        if sd.min() < 0:  # part of the robot inside the box
            assert got < 0
        else:  # the nearest robot point's distance, to the sampling's resolution (1 cm)
            assert got == pytest.approx(sd.min(), abs=0.011) and got >= 0 or (got < 0 and sd.min() < 0.011)
