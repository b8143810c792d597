"""Shortest-path lengths for SPL: exact when the way is straight, close to analytic around a wall."""

import math

import numpy as np
import pytest

from bevnav.robot.paths import nearest_segment, point_along, polyline_length
from bevnav.sim.planner import GridMap


def wall_map(res=0.05):
    wall = np.array([[0.0, 0.0, 0.0, 0.1, 2.0, 0.0, 1.0]])  # x in [-0.1, 0.1], y in [-2, 2]
    return GridMap.from_prisms((-5, 5, -5, 5), res, wall, np.zeros((0, 5)), 0.3, 0.4)


def test_straight_line_when_free():
    m = wall_map()
    assert m.path_length((-2.0, 3.0), (2.0, 3.0)) == pytest.approx(4.0)


def test_detour_around_a_wall_is_close_to_the_analytic_shortest_path():
    # tangent lines to the inflated wall end's rounded corners (r = 0.3 about (+-0.1, 2)), plus arcs
    p, c, r = np.array([-2.0, 0.0]), np.array([-0.1, 2.0]), 0.3
    d = np.linalg.norm(c - p)
    tangent = math.sqrt(d * d - r * r)
    ang_cp = math.atan2(p[1] - c[1], p[0] - c[0])
    touch = (ang_cp - math.acos(r / d)) % (2 * math.pi)  # angle of the tangent point on the circle
    arc = touch - math.pi / 2  # from the tangent point to the top of the corner circle
    exact = 2 * (tangent + r * arc) + 0.2  # symmetric, plus the flat 0.2 m across the wall's top
    assert exact == pytest.approx(6.236, abs=1e-3)
    got = wall_map().path_length((-2.0, 0.0), (2.0, 0.0))
    assert exact < got < exact * 1.03


def test_unreachable_goal_is_inf():
    box = np.array([[0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0]])
    ring = np.array([[3.0, 0.0, 0.0, 0.1, 1.5, 0.0, 1.0], [-3.0, 0.0, 0.0, 0.1, 1.5, 0.0, 1.0],
                     [0.0, 3.0, 0.0, 3.1, 0.1, 0.0, 1.0], [0.0, -3.0, 0.0, 3.1, 0.1, 0.0, 1.0],
                     [3.0, 2.0, 0.0, 0.1, 1.1, 0.0, 1.0], [-3.0, 2.0, 0.0, 0.1, 1.1, 0.0, 1.0],
                     [3.0, -2.0, 0.0, 0.1, 1.1, 0.0, 1.0], [-3.0, -2.0, 0.0, 0.1, 1.1, 0.0, 1.0]])
    m = GridMap.from_prisms((-5, 5, -5, 5), 0.05, np.vstack([box, ring]), np.zeros((0, 5)), 0.3, 0.4)
    assert math.isinf(m.path_length((-4.5, -4.5), (2.0, 2.0)))  # inside a closed room
    assert math.isinf(m.path_length((0.0, 0.0), (2.0, 2.0)))  # start inside an obstacle


def test_episode_boxes_are_added_to_the_map():
    m = wall_map()
    free = m.path_length((-2.0, 3.0), (2.0, 3.0))
    blocked = m.with_prisms(np.array([[0.0, 3.0, 0.0, 0.25, 0.2, 0.0, 0.3]]), np.zeros((0, 5)), 0.3, 0.4)
    assert blocked.path_length((-2.0, 3.0), (2.0, 3.0)) > free
    assert m.path_length((-2.0, 3.0), (2.0, 3.0)) == free  # the static map is unchanged


def test_the_grid_blocks_exactly_the_cells_within_the_inflation_of_any_prism():
    """from_prisms rasterises each prism over its bounding square only: the same cells as the
    signed distance of every cell centre to every prism (rotated boxes, cylinders, a prism
    raised above the robot that must not count)."""
    from bevnav.sim.geometry import clearance

    rng = np.random.default_rng(3)
    boxes = np.column_stack([rng.uniform(-4, 4, (12, 2)), rng.uniform(0, math.pi, 12), rng.uniform(0.05, 1.0, (12, 2)),
                             np.r_[np.zeros(11), 1.0], np.full(12, 2.0)])  # the last box floats at 1 m
    cyls = np.column_stack([rng.uniform(-4, 4, (30, 2)), rng.uniform(0.05, 0.3, 30), np.zeros(30), np.ones(30)])
    extent, res, inflate = (-5.0, 5.0, -4.0, 4.5), 0.05, 0.35
    grid = GridMap.from_prisms(extent, res, boxes, cyls, inflate, 0.4)
    gx = extent[0] + (np.arange(grid.blocked.shape[0]) + 0.5) * res
    gy = extent[2] + (np.arange(grid.blocked.shape[1]) + 0.5) * res
    pts = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(1, -1, 2)
    d = clearance(pts, boxes[None], np.array([len(boxes)]), cyls[None], np.array([len(cyls)]), 0.4)
    assert grid.blocked.shape == (200, 170)
    assert np.array_equal(grid.blocked, (d[0] < inflate).reshape(grid.blocked.shape))
    assert 0.1 < grid.blocked.mean() < 0.9


def test_the_path_runs_from_start_to_goal_and_its_length_is_the_path_length():
    m = wall_map()
    path = m.path((-2.0, 0.0), (2.0, 0.0))
    assert np.allclose(path[0], (-2.0, 0.0)) and np.allclose(path[-1], (2.0, 0.0)) and len(path) >= 3
    assert m.path_length((-2.0, 0.0), (2.0, 0.0)) == polyline_length(path)
    assert all(m.segment_free(a, b) for a, b in zip(path[:-1], path[1:]))
    assert len(m.path((-2.0, 3.0), (2.0, 3.0))) == 2  # in sight: the straight line
    assert m.path((0.0, 0.0), (2.0, 0.0)) is None  # the start inside the inflated wall


def test_a_lookahead_point_walks_along_the_path_from_the_robots_projection():
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 3.0]])
    assert np.allclose(point_along(path, np.array([0.5, 0.3]), 0, 2.0), (2.0, 0.5))  # round the corner
    assert np.allclose(point_along(path, np.array([1.9, 1.0]), 1, 5.0), (2.0, 3.0))  # past the end: the goal
    seg, off = nearest_segment(path, np.array([2.2, 2.0]))
    assert seg == 1 and off == pytest.approx(0.2)
    assert nearest_segment(path, np.array([0.5, 0.1]), first=1)[0] == 1  # never back before `first`


def _clearance_along(grid: GridMap, path: np.ndarray, obstacles) -> float:
    """The least distance (beyond the 0.3 m inflation) from the path to any obstacle box."""
    from scipy.ndimage import distance_transform_edt

    clear = distance_transform_edt(~grid.blocked) * grid.res
    pts = [a + t * (b - a) for a, b in zip(path[:-1], path[1:]) for t in np.linspace(0, 1, 200)]
    return min(clear[grid.cell(*p)] for p in pts[5:-5])  # away from start and goal


def test_a_guide_path_keeps_a_margin_from_a_corner_the_shortest_path_grazes():
    m = wall_map()
    start, goal = (-2.0, 0.0), (2.0, 0.0)
    shortest, guide = m.path(start, goal), m.guide_path(start, goal)
    assert _clearance_along(m, shortest, None) < 0.06  # round the wall's end at the inflation radius
    assert _clearance_along(m, guide, None) >= 0.3 - 0.05  # GUIDE_MARGIN, less a cell
    assert polyline_length(guide) < 1.15 * polyline_length(shortest)  # a detour of a few %
    assert np.allclose(guide[0], start) and np.allclose(guide[-1], goal)
    assert all(m.segment_free(a, b) for a, b in zip(guide[:-1], guide[1:]))


def test_a_guide_path_runs_down_the_middle_of_a_door_narrower_than_its_margin():
    # a wall across x = 0 with a 1.0 m door (y in [-0.5, 0.5]): 0.2 m of room beyond the radius
    wall = np.array([[0.0, 2.75, 0.0, 0.075, 2.25, 0.0, 1.0], [0.0, -2.75, 0.0, 0.075, 2.25, 0.0, 1.0]])
    m = GridMap.from_prisms((-5, 5, -5, 5), 0.05, wall, np.zeros((0, 5)), 0.3, 0.4)
    start, goal = (-2.0, 2.5), (2.0, 1.5)  # both above the door: the shortest way hugs its upper frame
    shortest, guide = m.path(start, goal), m.guide_path(start, goal)
    y_door = lambda p: np.interp(0.0, p[:, 0], p[:, 1])  # where the path crosses the wall
    assert abs(y_door(guide)) < 0.08  # the door's middle
    assert y_door(shortest) > 0.12  # the shortest cuts along the frame
    assert _clearance_along(m, guide, None) >= 0.2 - 0.06


def test_a_lookahead_stops_at_a_corner_it_cannot_see_past():
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    xy = np.array([1.0, 0.0])
    assert np.allclose(point_along(path, xy, 0, 2.0), [2.0, 1.0])  # round the corner
    assert np.allclose(point_along(path, xy, 0, 2.0, visible=lambda a, b: True), [2.0, 1.0])
    assert np.allclose(point_along(path, xy, 0, 2.0, visible=lambda a, b: False), [2.0, 0.0])  # the corner
    assert np.allclose(point_along(path, xy, 0, 0.5, visible=lambda a, b: False), [1.5, 0.0])  # on its own leg
