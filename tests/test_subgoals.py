"""Subgoals (EnvSpec.subgoals): the policy is handed a point along the planned path instead of
the goal, as move_base hands a local controller its global plan; re-planned when it strays."""

import numpy as np
import pytest

from bevnav.envs import make_vec_env
from bevnav.robot.body import goal_observation
from bevnav.robot.paths import nearest_segment, polyline_length

WORLD = "proc:rooms:1000001"  # goals in other rooms, behind walls


def test_without_subgoals_the_observation_is_the_goal_and_with_them_a_point_on_the_path():
    plain = make_vec_env(WORLD, num_envs=4, seed=3)
    led = make_vec_env(WORLD, num_envs=4, seed=3, subgoals=2.0)
    o_plain, _ = plain.reset(seed=3)
    o_led, _ = led.reset(seed=3)
    w = led.core.world
    assert np.array_equal(o_plain["points"], o_led["points"])  # the same episodes
    assert np.allclose(o_plain["goal"], goal_observation(w.pose, w.goal))
    for e in range(4):
        path = w.paths[e]  # the guide path (GridMap.guide_path), no shorter than SPL's shortest one
        assert np.allclose(path[0], w.pose[e, :2]) and np.allclose(path[-1], w.goal[e])
        assert w.optimal_path_length[e] - 1e-9 <= polyline_length(path) < 1.3 * w.optimal_path_length[e]
        assert np.allclose(plain.core.world.optimal_path_length, w.optimal_path_length)  # SPL's path: the same
        if w.optimal_path_length[e] > 2.0:  # the subgoal: 2 m along the path, in the robot's frame
            d, bearing = o_led["goal"][e]
            sub = w.pose[e, :2] + d * np.array([np.cos(w.pose[e, 2] + bearing), np.sin(w.pose[e, 2] + bearing)])
            assert d <= 2.0 + 1e-4  # 2 m along a path that may turn
            along = [np.linalg.norm(sub - (a + t * (b - a))) for a, b in zip(path[:-1], path[1:])
                     for t in np.linspace(0, 1, 200)]
            assert min(along) < 0.02
        else:
            assert np.allclose(o_led["goal"][e], o_plain["goal"][e])


def test_a_robot_that_strays_from_its_path_gets_a_new_one_from_where_it_is():
    env = make_vec_env(WORLD, num_envs=1, seed=0, subgoals=2.0)
    env.reset(seed=0)
    w, core = env.core.world, env.core
    old = w.paths[0].copy()
    grid = w.spawners[0].map
    free = np.argwhere(~grid.blocked)
    xy = grid.x0 + (free + 0.5) * grid.res
    x0, x1, y0, y1 = w.scenario.spawn.region  # inside the walls
    inside = (xy[:, 0] > x0) & (xy[:, 0] < x1) & (xy[:, 1] > y0) & (xy[:, 1] < y1)
    far = [p for p in xy[inside][::97] if nearest_segment(old, p)[1] > 1.5]
    w.pose[0, :2] = far[0]  # carried off: 1.5 m from its path, where the grid has room
    core.targets(np.array([0]))
    assert np.allclose(w.paths[0][0], far[0]) and np.allclose(w.paths[0][-1], w.goal[0])
    assert nearest_segment(w.paths[0], far[0])[1] < 1e-9


def test_remaining_length_goes_along_the_path():
    from bevnav.robot.paths import remaining_length

    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])  # an L: 4 m
    assert remaining_length(path, np.array([0.0, 0.0])) == pytest.approx(4.0)
    assert remaining_length(path, np.array([1.0, 0.5])) == pytest.approx(0.5 + 1.0 + 2.0)  # off the first leg
    assert remaining_length(path, np.array([2.0, 1.0]), first=1) == pytest.approx(1.0)
    assert remaining_length(path, np.array([3.0, 3.0])) == pytest.approx(np.hypot(1.0, 1.0))  # past the end


def test_with_subgoals_progress_is_measured_along_the_path_not_straight_at_the_goal():
    """A robot that follows its path through a door away from the goal is rewarded for it: the
    shaping's d_prev - d is the remaining path's, as the subgoals lead (rooms: goals behind walls)."""
    from bevnav.robot.paths import remaining_length

    env = make_vec_env(WORLD, num_envs=4, seed=3, subgoals=2.0, velocity_weight=0.0, progress_weight=1.0)
    env.reset(seed=3)
    w, core = env.core.world, env.core
    seen_detour = False
    for e in range(4):  # carry each robot 0.3 m along its path, from a point where the path turns away
        path = w.paths[e]
        for k in range(1, len(path) - 1):
            a, b = path[k], path[k + 1]
            step = (b - a) / np.linalg.norm(b - a) * min(0.3, np.linalg.norm(b - a))
            if np.linalg.norm(b - w.goal[e]) > np.linalg.norm(a - w.goal[e]) + 0.05:
                break
        else:
            continue
        seen_detour = True
        core.path_segment[e] = k
        old = np.tile(w.pose[:, :2], 1)
        old[e] = a
        w.pose[e, :2] = a + step
        active = np.zeros(4, bool)
        active[e] = True
        core.prev_dist[e] = np.linalg.norm(a - w.goal[e])
        progress = core.path_progress(old, w.goal_polar()[:, 0], active)
        assert progress[e] == pytest.approx(np.linalg.norm(step), abs=1e-6)  # along: +0.3 m
        assert np.linalg.norm(w.pose[e, :2] - w.goal[e]) > core.prev_dist[e]  # straight at the goal: further
        assert progress[e] == pytest.approx(remaining_length(path, a, k) - remaining_length(path, a + step, k))
    assert seen_detour


def test_subgoals_are_a_flag_of_train_and_eval_and_refuse_a_negative_distance():
    from bevnav.errors import BevnavError
    from bevnav.task import EnvSpec

    assert EnvSpec(subgoals=3.0).for_evaluation().subgoals == 3.0  # a policy is evaluated as it trained
    with pytest.raises(BevnavError, match="subgoals: must be >= 0"):
        EnvSpec(subgoals=-1.0)


def test_a_subgoal_step_is_rewarded_with_the_progress_along_the_path():
    from bevnav.robot.paths import remaining_length

    env = make_vec_env(WORLD, num_envs=4, seed=3, subgoals=2.0, velocity_weight=0.0, progress_weight=1.0)
    env.reset(seed=3)
    w, core = env.core.world, env.core
    paths, segs, old = [p.copy() for p in w.paths], core.path_segment.copy(), w.pose[:, :2].copy()
    _, reward, term, trunc, _ = env.step(np.tile([0.0, 0.3], (4, 1)).astype(np.float32))
    expected = [remaining_length(p, o, s) - remaining_length(p, x, s) for p, o, s, x in zip(paths, old, segs, w.pose[:, :2])]
    live = ~(term | trunc)
    assert np.allclose(reward[live], np.array(expected)[live], atol=1e-6)


def test_a_goal_seeker_that_follows_the_subgoals_reaches_goals_in_other_rooms():
    """The goal-seeker ignores the cloud: what it reaches, the subgoals led it to. Without them
    it drives at the wall between; along the shortest path it clipped door frames (SR 0.24 on
    100 held-out worlds, 0.90 along the guide path)."""
    from bevnav.worldsets import evaluate_worlds

    led = evaluate_worlds("goal-seeker", "proc:rooms", list(range(10)), subgoals=1.5)["metrics"]["sr"]
    plain = evaluate_worlds("goal-seeker", "proc:rooms", list(range(10)), subgoals=0.0)["metrics"]["sr"]
    assert led >= 0.7 and plain <= 0.2
