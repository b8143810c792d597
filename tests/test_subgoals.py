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
        path = w.paths[e]
        assert polyline_length(path) == pytest.approx(w.optimal_path_length[e])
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


def test_subgoals_are_a_flag_of_train_and_eval_and_refuse_a_negative_distance():
    from bevnav.errors import BevnavError
    from bevnav.task import EnvSpec

    assert EnvSpec(subgoals=3.0).for_evaluation().subgoals == 3.0  # a policy is evaluated as it trained
    with pytest.raises(BevnavError, match="subgoals: must be >= 0"):
        EnvSpec(subgoals=-1.0)
