"""Pedestrians (bevnav.sim.crowd): PEDSIM's social force model, batched over envs."""

from __future__ import annotations

import numpy as np
import pytest

from bevnav.bench.crowd import pysocialforce_simulator, wall_segments
from bevnav.sim.crowd import Crowd, SocialForceParams, spawn_positions
from bevnav.sim.geometry import capsules_from_prisms
from bevnav.sim.scenario import load_scenario, pedestrian_routes, select_pedestrians

RADIUS = SocialForceParams().radius


@pytest.fixture(scope="module")
def lobby():
    s = load_scenario("lobby")
    picked = select_pedestrians(s, 20)
    routes, lens = pedestrian_routes(s, picked)
    return s, picked, routes, lens, capsules_from_prisms(s.boxes, s.cylinders)


def _lobby_crowd(lobby, num_envs, seed, **kw):
    s, picked, routes, lens, _ = lobby
    rng = np.random.default_rng(seed)
    crowd = Crowd(num_envs, routes, lens, **kw)
    crowd.reset(np.arange(num_envs), np.stack([spawn_positions(s, picked, rng) for _ in range(num_envs)]))
    return crowd


def _box_signed_distance(p, boxes):
    """(P, 2) points, (N, 7) boxes -> (P, N) signed distance to each box (negative inside)."""
    d = p[:, None, :] - boxes[None, :, :2]
    c, s = np.cos(boxes[:, 2]), np.sin(boxes[:, 2])
    qx = np.abs(d[..., 0] * c + d[..., 1] * s) - boxes[:, 3]
    qy = np.abs(-d[..., 0] * s + d[..., 1] * c) - boxes[:, 4]
    return np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0)


def _segments_cross(a0, a1, segs):
    """Does the move a0 -> a1 ((P, 2) each) properly cross any segment (S, 4)? -> (P,) bool."""
    def orient(p, q, r):
        return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))
    p, q = a0[:, None, :], a1[:, None, :]
    s0, s1 = segs[None, :, :2], segs[None, :, 2:]
    return np.any((orient(p, q, s0) * orient(p, q, s1) < 0) & (orient(s0, s1, p) * orient(s0, s1, q) < 0), axis=1)


def test_lobby_pedestrians_stay_apart_and_never_enter_or_cross_walls(lobby):
    s, picked, routes, lens, caps = lobby
    E = 4
    crowd = _lobby_crowd(lobby, E, seed=7)
    walls = s.boxes[s.boxes[:, 5] < 1.7]
    centre_lines = wall_segments(walls)
    min_pair, min_clear = np.inf, np.inf
    for k in range(600):  # 60 s
        before = crowd.pos.copy()
        crowd.step(0.1, caps)
        assert np.all(np.isfinite(crowd.pos)) and np.all(np.isfinite(crowd.vel))
        for e in range(E):
            min_clear = min(min_clear, _box_signed_distance(crowd.pos[e], walls).min())
            assert not _segments_cross(before[e], crowd.pos[e], centre_lines).any(), f"a pedestrian crossed a wall at t={k / 10}"
        if k >= 30:  # PEDSIM spawns a group's members anywhere in a dx x dy rectangle: allow 3 s to spread
            d = np.linalg.norm(crowd.pos[:, :, None] - crowd.pos[:, None], axis=-1)
            d[:, np.eye(d.shape[1], dtype=bool)] = np.inf
            min_pair = min(min_pair, d.min())
    # Agent centres stay outside every wall by more than the body radius (the obstacle force
    # balances the desired force about 0.1 m beyond it; measured ~0.42 m).
    assert min_clear > RADIUS
    # libpedsim's social force (Moussaid 2009) depends on centre distance only, with no body
    # or contact term, so passing pedestrians may brush as in PEDSIM; over 4 x 20 agents x 60 s
    # the closest approach measured 0.17-0.35 m (typical 0.3 m). 0.15 m rules out agents
    # walking through each other.
    assert min_pair > 0.15


def test_head_on_pedestrians_sidestep_without_overlap_ours_and_pysocialforce():
    # A 0.1 m lateral offset: an exactly symmetric head-on pair deadlocks in the model
    # (theta = 0 gives no sideways force), in libpedsim and PySocialForce alike.
    start = np.array([[-5.0, 0.0], [5.0, 0.1]])
    goal = np.array([[6.0, 0.0], [-6.0, 0.1]])
    routes = np.concatenate([goal, np.full((2, 1), 0.3)], axis=1)[:, None, :]
    crowd = Crowd(1, routes, np.array([1, 1]))
    crowd.reset([0], start[None])
    traj = []
    for _ in range(100):
        crowd.step(0.1)
        traj.append(crowd.pos[0].copy())
    traj = np.array(traj)
    dist = np.linalg.norm(traj[:, 0] - traj[:, 1], axis=1)
    assert traj[-1, 0, 0] > 3 and traj[-1, 1, 0] < -3, "they pass each other"
    assert dist.min() > 2 * RADIUS
    assert traj[:, 0, 1].min() < -0.2 and traj[:, 1, 1].max() > 0.1 + 0.2, "each steps to its right"

    sim = pysocialforce_simulator(start, goal, None, step_width=0.04)
    sim.step(250)
    st = sim.get_states()[0][:, :, :2]
    dist = np.linalg.norm(st[:, 0] - st[:, 1], axis=1)
    lateral = np.abs(st[:, :, 1] - start[None, :, 1]).max(axis=0)
    assert st[-1, 0, 0] > 3 and st[-1, 1, 0] < -3
    assert lateral.sum() > 0.3
    # PySocialForce leaves its angle theta unwrapped, so for one of the two theta ~ 2 pi and
    # only the other sidesteps: a tighter pass (0.62 m measured). 0.5 m keeps shoulders apart.
    assert dist.min() > 0.5


def test_agents_loop_through_waypoints_at_desired_speed():
    square = np.array([[3.0, -3.0, 0.5], [3.0, 3.0, 0.5], [-3.0, 3.0, 0.5], [-3.0, -3.0, 0.5]])
    crowd = Crowd(1, square[None], np.array([4]))
    crowd.reset([0], np.array([[[0.0, -3.0]]]))
    visited = [0]
    for _ in range(600):
        crowd.step(0.1)
        if crowd.wp[0, 0] != visited[-1]:
            visited.append(int(crowd.wp[0, 0]))
    # 24 m square, corners reached 0.5 m early: 2 laps or more in 60 s at ~1 m/s
    assert len(visited) >= 9
    assert visited[:9] == [0, 1, 2, 3, 0, 1, 2, 3, 0]


def test_speed_in_open_space_is_the_desired_speed():
    crowd = Crowd(1, np.array([[[100.0, 0.0, 0.5]]]), np.array([1]))
    crowd.reset([0], np.zeros((1, 1, 2)))
    crowd.step(3.0)  # relaxation: v(t) = v0 (1 - exp(-t / tau))
    x0 = crowd.pos[0, 0, 0]
    crowd.step(5.0)
    assert np.linalg.norm(crowd.vel[0, 0]) == pytest.approx(1.0, abs=0.01)
    assert (crowd.pos[0, 0, 0] - x0) / 5.0 == pytest.approx(1.0, abs=0.01)
    assert crowd.heading[0, 0] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("parallel", [False, True])
def test_batched_envs_step_identically_to_separate_crowds(lobby, parallel):
    s, picked, routes, lens, caps = lobby
    E = 3
    batched = _lobby_crowd(lobby, E, seed=3, parallel=parallel)
    obstacles = np.stack([caps] * E)
    n_obs = np.array([len(caps), 40, len(caps)])  # env 1 sees fewer obstacles
    robot_pos = np.array([[5.0, 10.0], [15.0, 12.0], [25.0, 18.0]])
    robot_vel = np.array([[0.5, 0.0], [0.0, -0.3], [0.0, 0.0]])
    singles = []
    for e in range(E):
        c = Crowd(1, routes, lens)
        c.reset([0], batched.pos[e:e + 1].copy())
        singles.append(c)
    for _ in range(50):
        batched.step(0.1, obstacles, n_obs, robot_pos, robot_vel, 0.3)
        for e, c in enumerate(singles):
            c.step(0.1, obstacles[e:e + 1], n_obs[e:e + 1], robot_pos[e:e + 1], robot_vel[e:e + 1], 0.3)
    for e, c in enumerate(singles):
        np.testing.assert_array_equal(batched.pos[e], c.pos[0])
        np.testing.assert_array_equal(batched.vel[e], c.vel[0])
        np.testing.assert_array_equal(batched.wp[e], c.wp[0])
        np.testing.assert_array_equal(batched.heading[e], c.heading[0])
    assert not np.array_equal(batched.pos[0], batched.pos[1])


@pytest.mark.parametrize("avoid", [True, False])
def test_robot_is_avoided_only_when_avoid_robot(avoid):
    crowd = Crowd(1, np.array([[[6.0, 0.0, 0.3]]]), np.array([1]), SocialForceParams(avoid_robot=avoid))
    crowd.reset([0], np.array([[[-5.0, 0.0]]]))
    robot = np.array([[0.0, 0.05]])  # standing nearly in the way
    closest, lateral = np.inf, 0.0
    for _ in range(100):
        crowd.step(0.1, None, None, robot, np.zeros((1, 2)), 0.3)
        closest = min(closest, np.linalg.norm(crowd.pos[0, 0] - robot[0]))
        lateral = max(lateral, abs(crowd.pos[0, 0, 1]))
    if avoid:
        assert closest > 0.3 + RADIUS  # never touches the robot's disc
        assert lateral > 0.2
    else:
        assert closest < 0.1 and lateral == 0.0  # walks straight through


def test_no_nan_when_agents_coincide_or_sit_on_waypoints_or_obstacles():
    routes = np.array([[[5.0, 0.0, 0.5]], [[5.0, 0.0, 0.5]], [[0.0, 3.0, 0.5]], [[0.0, 0.0, 0.0]]])
    crowd = Crowd(1, routes, np.array([1, 1, 1, 0]))  # the last has no route: it stands still
    pos = np.array([[[0.0, 0.0], [0.0, 0.0], [0.0, 3.0], [2.0, -2.0]]])  # two coincide, one on its waypoint
    crowd.reset([0], pos)
    capsule = np.array([[1.0, -2.0, 3.0, -2.0, 0.1], [2.0, -2.0, 2.0, -2.0, 0.2]])  # agent 3 on both axes
    for _ in range(20):
        crowd.step(0.1, capsule, None, np.array([[0.0, 3.0]]), np.zeros((1, 2)), 0.3)  # robot on agent 2
        assert np.all(np.isfinite(crowd.pos)) and np.all(np.isfinite(crowd.vel)) and np.all(np.isfinite(crowd.heading))
    assert np.linalg.norm(crowd.pos[0, 0] - crowd.pos[0, 1]) > 0.1


def test_step_is_deterministic_and_heading_kept_at_rest():
    routes = np.array([[[5.0, 5.0, 1.0]], [[0.0, 0.0, 0.0]]])  # agent 1 has no route, 50 m away
    a, b = Crowd(1, routes, np.array([1, 0])), Crowd(1, routes, np.array([1, 0]))
    for c in (a, b):
        c.reset([0], np.array([[[0.0, 0.0], [50.0, 0.0]]]))
    assert a.heading[0, 0] == pytest.approx(np.pi / 4)  # faces its waypoint after reset
    for _ in range(150):  # walks into the waypoint area (its only one) and comes to rest there
        a.step(0.1)
        b.step(0.1)
    np.testing.assert_array_equal(a.pos, b.pos)
    assert np.linalg.norm(a.vel[0, 0]) < SocialForceParams().heading_min_speed
    assert np.linalg.norm(a.pos[0, 0] - [5.0, 5.0]) <= 1.0
    assert a.heading[0, 0] == pytest.approx(np.pi / 4)
    assert a.heading[0, 1] == 0.0 and np.all(a.pos[0, 1] == [50.0, 0.0])


def test_step_rounds_substeps_up_and_advances_exactly_duration():
    crowd = Crowd(1, np.array([[[100.0, 0.0, 0.5]]]), np.array([1]), SocialForceParams(max_speed_factor=1.0))
    crowd.reset([0], np.zeros((1, 1, 2)))
    crowd.step(5.0)
    x = crowd.pos[0, 0, 0]
    crowd.step(0.1)  # 3 substeps of 1/30 s at full speed
    assert crowd.pos[0, 0, 0] - x == pytest.approx(0.1, abs=1e-3)


def test_capsules_from_prisms_geometry():
    boxes = np.array([
        [1.0, 2.0, 0.0, 2.0, 0.5, 0.0, 1.0],         # long along x
        [0.0, 0.0, np.pi / 2, 1.0, 0.25, 0.0, 2.0],  # rotated: long along world y
        [5.0, 5.0, 0.0, 0.3, 1.0, 0.0, 1.0],         # hy > hx: long along its y axis
        [9.0, 9.0, 0.0, 1.0, 1.0, 1.8, 2.5],         # above heads: skipped
    ])
    cyl = np.array([[3.0, -1.0, 0.4, 0.0, 1.0], [7.0, 7.0, 0.4, 2.0, 3.0]])
    caps = capsules_from_prisms(boxes, cyl)
    np.testing.assert_allclose(caps, [
        [-0.5, 2.0, 2.5, 2.0, 0.5],
        [0.0, -0.75, 0.0, 0.75, 0.25],
        [5.0, 4.3, 5.0, 5.7, 0.3],
        [3.0, -1.0, 3.0, -1.0, 0.4],
    ], atol=1e-12)

    def capsule_distance(p, c):
        d = c[2:4] - c[:2]
        t = np.clip(np.dot(p - c[:2], d) / max(np.dot(d, d), 1e-300), 0, 1)
        return np.linalg.norm(p - (c[:2] + t * d)) - c[4]

    # exact on the long faces and at the centres of the short faces, rounded at the corners
    b = boxes[0]
    for p in ([1.0, 2.5], [0.0, 1.5], [3.0, 2.0], [-1.0, 2.0], [1.0, 3.0]):
        sd = _box_signed_distance(np.array([p]), b[None])[0, 0]
        assert capsule_distance(np.array(p), caps[0]) == pytest.approx(sd, abs=1e-12)
    corner = np.array([3.0, 2.5])
    assert capsule_distance(corner, caps[0]) == pytest.approx((np.sqrt(2) - 1) * 0.5)
    assert capsules_from_prisms(np.zeros((0, 7)), np.zeros((0, 5))).shape == (0, 5)


def test_spawn_positions_lie_in_group_rectangles_and_follow_the_seed(lobby):
    s, picked, *_ = lobby
    a = spawn_positions(s, picked, np.random.default_rng(1))
    b = spawn_positions(s, picked, np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)
    for (g, _), p in zip(picked, a):
        grp = s.pedestrian_groups[g]
        assert abs(p[0] - grp.x) <= grp.dx / 2 and abs(p[1] - grp.y) <= grp.dy / 2


def test_bad_shapes_raise_clear_errors():
    crowd = Crowd(2, np.zeros((3, 1, 3)), np.ones(3, dtype=int))
    with pytest.raises(ValueError, match="pos must be"):
        crowd.reset([0], np.zeros((1, 2, 2)))
    with pytest.raises(ValueError, match="obstacles must be"):
        crowd.step(0.1, np.zeros((3, 4, 5)))
    with pytest.raises(ValueError, match="route_len"):
        Crowd(1, np.zeros((3, 1, 3)), np.full(3, 2))
