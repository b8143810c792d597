"""The DWA local planner: free space, an obstacle ahead, a boxed-in robot, and its evaluation
as a baseline (``bevnav eval --planner dwa``)."""

import json

import numpy as np
import pytest

from bevnav.deploy.dwa import DWAPlanner


def wall(x: float, y0: float, y1: float, n: int = 60) -> np.ndarray:
    """Points of a 1 m tall wall across x = ``x`` from y0 to y1 (base_link)."""
    y = np.linspace(y0, y1, n)
    return np.concatenate([np.stack([np.full(n, x), y, np.full(n, z)], 1) for z in (0.1, 0.5, 1.0)])


def test_free_space_drives_straight_at_the_goal_at_full_speed():
    planner = DWAPlanner()
    prev = np.array([1.0, 0.0])  # already driving: the window reaches full speed
    action = planner(np.zeros((1024, 3)), np.array([5.0, 0.0]), prev)
    assert action[0] == pytest.approx(1.0) and abs(action[1]) < 0.1
    left = planner(np.zeros((1024, 3)), np.array([5.0, 1.0]), np.array([0.5, 0.0]))
    assert left[1] > 0.2  # the goal 57 deg to the left: it turns left


def test_an_obstacle_ahead_is_avoided_not_driven_into():
    planner = DWAPlanner()
    cloud = wall(0.9, -0.4, 0.4)  # a 0.8 m wide obstacle 0.9 m ahead, the goal behind it
    action = planner(cloud, np.array([4.0, 0.0]), np.array([0.6, 0.0]))
    v, w = (action[0] + 1) / 2, action[1]
    poses = planner.arcs(np.array([v]), np.array([w]))[0]
    gaps = np.linalg.norm(poses[:, None, :2] - cloud[None, :, :2], axis=-1).min()
    assert gaps > planner.radius  # the chosen arc keeps its disc off the obstacle
    assert abs(w) > 0.2 or v < 0.3  # it steers around or slows, rather than driving straight on


def test_a_boxed_in_robot_turns_in_place_toward_the_goal():
    theta = np.linspace(-np.pi, np.pi, 200)
    ring = np.stack([0.34 * np.cos(theta), 0.34 * np.sin(theta), np.full(200, 0.2)], 1)
    action = DWAPlanner()(ring, np.array([3.0, -1.0]), np.array([0.0, 0.0]))
    assert action[0] == pytest.approx(-1.0) and action[1] < 0  # v = 0, turning right, where the goal is


def test_eval_planner_dwa_reports_like_a_policy(tmp_path):
    from bevnav.cli import main

    out = tmp_path / "dwa.json"
    assert main(["eval", "--planner", "dwa", "--world", "square", "--episodes", "4", "--num-envs", "2",
                 "--max-steps", "150", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["method"] == "dwa" and report["num_episodes"] == 4
    assert 0.0 <= report["metrics"]["sr"] <= 1.0 and len(report["episodes"]) == 4
