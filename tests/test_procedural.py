"""Procedural worlds: seeded, solvable for the disc, loadable by name, one-line errors."""

import math

import numpy as np
import pytest

from bevnav.errors import ScenarioError
from bevnav.sim.planner import GridMap
from bevnav.sim.procedural import FAMILIES, HELD_OUT, procedural_scenario_dict
from bevnav.sim.scenario import load_scenario
from bevnav.sim.spawn import Spawner


def test_a_world_is_a_function_of_its_family_and_seed():
    for family in FAMILIES:
        a, b = procedural_scenario_dict(f"proc:{family}:4"), procedural_scenario_dict(f"proc:{family}:4")
        assert a == b
        assert procedural_scenario_dict(f"proc:{family}:5") != a
    assert "held-out" in procedural_scenario_dict(f"proc:pillars:{HELD_OUT + 2}")["meta"]["description"]


@pytest.mark.parametrize("family", FAMILIES)
def test_every_drawn_episode_has_a_path_for_the_disc(family):
    for seed in range(3):
        sc = load_scenario(f"proc:{family}:{seed}")
        assert sc.name == f"proc:{family}:{seed}" and len(sc.boxes) >= 4  # walled in
        spawner = Spawner(sc, robot_radius=0.3, robot_height=0.4)
        grid = GridMap.from_prisms(sc.extent, 0.05, sc.boxes, sc.cylinders, 0.3, 0.4)
        rng = np.random.default_rng(seed)
        for _ in range(8):
            ep = spawner.sample(rng)
            assert math.isfinite(grid.path_length(ep.start[:2], ep.goal)), (family, seed, ep.start, ep.goal)


def test_clutter_is_a_field_between_a_fixed_start_and_goal():
    sc = load_scenario("proc:clutter:7")
    (start,), (goal,) = sc.spawn.starts, sc.spawn.goals
    assert start[2] == pytest.approx(math.pi / 2) and goal[1] - start[1] > 6.0
    cyl = sc.cylinders
    assert len(cyl) > 0 and np.all((cyl[:, 1] > start[1]) & (cyl[:, 1] < goal[1]))  # the field lies between them
    assert np.allclose(cyl[:, 2], 0.075)  # BARN's cylinders


@pytest.mark.parametrize("name", ["proc:forest:1", "proc:rooms", "proc:rooms:x", "proc:rooms:-1"])
def test_a_bad_procedural_name_is_a_one_line_error(name):
    with pytest.raises(ScenarioError, match="a procedural world is proc:FAMILY:SEED, FAMILY one of clutter, rooms"):
        load_scenario(name)


def test_an_env_runs_in_a_procedural_world():
    from bevnav.envs import make_env

    env = make_env("proc:rooms:2", seed=0)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, reward, term, trunc, info = env.step(np.array([0.5, 0.0]))
    assert obs["points"].shape[-1] == 3 and np.isfinite(reward)
    env.close()
