"""Procedural worlds: seeded, solvable for the disc, loadable by name, one-line errors."""

import math

import numpy as np
import pytest

from bevnav.errors import ScenarioError
from bevnav.sim.planner import GridMap
from bevnav.sim.procedural import FAMILIES, HELD_OUT, MIXES, mix_family, procedural_scenario_dict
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
        assert sc.name == f"proc:{family}:{seed}" and len(sc.boxes) >= (3 if family == "field" else 4)  # walled in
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


def test_clutter_fields_are_about_as_dense_as_barns():
    """Unsolvable draws are redrawn at their density before they are thinned, so the fields
    keep about BARN's density of cylinders (BARN's interior: about 4 per m2, median)."""
    from bevnav.sim.barn import barn_scenario_dict

    barn = []
    for i in range(0, 200, 20):
        c = np.array([[q["x"], q["y"]] for q in barn_scenario_dict(f"barn:{i}")["cylinder"]])
        inner = (c[:, 0] > -4.3) & (c[:, 0] < -0.05)  # the two outer columns are the side walls
        barn.append(inner.sum() / (4.25 * 9.6))
    ours = []
    for seed in range(10):
        t = procedural_scenario_dict(f"proc:clutter:{seed}")
        width, y_goal = 2 * (t["bounds"]["extent"][1] - 0.5), t["spawn"]["goals"][0][1]
        ours.append(len(t["cylinder"]) / ((width - 0.6) * (y_goal - 1.5 - 2.0)))  # field: 2 cells off each wall
    assert 0.6 < np.median(ours) / np.median(barn) < 1.4, (np.median(ours), np.median(barn))


def test_a_mixed_world_is_the_world_of_its_seeds_family():
    assert [mix_family("mix4", s) for s in range(5)] == ["clutter", "rooms", "pillars", "field", "clutter"]
    for mix in MIXES:
        for seed in (0, 1, 2, 3, HELD_OUT + 5):
            mixed = procedural_scenario_dict(f"proc:{mix}:{seed}")
            family = mix_family(mix, seed)
            assert mixed == procedural_scenario_dict(f"proc:{family}:{seed}")
            assert mixed["meta"]["name"] == f"proc:{family}:{seed}"


def test_a_field_world_is_the_clutter_field_in_a_corridor_open_past_it():
    from bevnav.envs import make_env

    t = procedural_scenario_dict("proc:field:3")
    (start,), (goal,) = t["spawn"]["starts"], t["spawn"]["goals"]
    cyl_y = [c["y"] for c in t["cylinder"]]
    wall_end = max(max(w["y1"], w["y2"]) for w in t["wall"])
    assert len(t["wall"]) == 3 and min(cyl_y) > start[1] + 1.9  # behind and beside; the field 2 m ahead
    assert max(cyl_y) < wall_end < goal[1] - 3.0 < t["bounds"]["extent"][3]  # open floor past the field
    env = make_env("proc:field:3", seed=0)
    env.reset(seed=0)
    env.unwrapped.core.world.pose[0, :2] = goal  # at the goal, facing on: nothing in view
    obs = env.unwrapped.core.observe([np.random.default_rng(0)])  # (any stream for the sensor's noise)
    assert not np.abs(obs["points"]).sum(axis=-1).any()  # every row padding: an empty cloud
    env.close()


def test_lanes_are_walked_along_clear_lines_by_their_pedestrians():
    from bevnav.envs import make_vec_env
    from bevnav.sim.geometry import clearance
    from bevnav.sim.procedural import LANE_CLEARANCE

    for seed in range(3):
        sc = load_scenario(f"proc:lanes:{seed}")
        assert sc.max_pedestrians == 12 and len(sc.pedestrian_groups) == 4
        for g in sc.pedestrian_groups:
            (ax, ay, _), (bx, by, _) = (sc.waypoints[w] for w in g.waypoints)
            assert math.hypot(bx - ax, by - ay) >= 4.0
            line = np.linspace([ax, ay], [bx, by], 50)[None]
            d = clearance(line, sc.boxes[None], np.array([len(sc.boxes)]), sc.cylinders[None],
                          np.array([len(sc.cylinders)]), 0.4)
            assert d.min() >= LANE_CLEARANCE - 1e-9
    env = make_vec_env("proc:lanes:1", pedestrians=12, num_envs=2, seed=0)
    env.reset(seed=0)
    start = env.core.world.crowd.pos.copy()
    for _ in range(30):
        env.step(np.tile([-1.0, 0.0], (2, 1)).astype(np.float32))  # the robot stands still
    assert env.core.world.crowd.pos.shape == (2, 12, 2)
    assert np.median(np.linalg.norm(env.core.world.crowd.pos - start, axis=-1)) > 1.0  # 3 s of walking
    env.close()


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


def test_each_env_plays_a_new_world_of_the_family_every_n_episodes_the_same_for_the_same_seed():
    from bevnav.envs import make_vec_env
    from bevnav.sim.procedural import HELD_OUT

    def worlds_played(seed):
        env = make_vec_env("proc:pillars:0", num_envs=2, seed=seed, new_world_every=2, max_steps=15)
        env.reset()
        played = [[s.name] for s in env.world.scenarios]
        for _ in range(120):  # 15-step episodes at most: several of each env's
            env.step(np.tile([-1.0, 1.0], (2, 1)))  # turning on the spot: every episode times out
            for e, s in enumerate(env.world.scenarios):
                if s.name != played[e][-1]:
                    played[e].append(s.name)
                    w = env.world  # the env's arrays hold its new world's prisms
                    assert np.array_equal(w.boxes[e, :w.static_nb[e]], s.boxes)
                    assert w.nb[e] == len(s.boxes) + w.num_random_boxes and w.nc[e] == len(s.cylinders)
        return played, env.core.episodes.copy()

    played, episodes = worlds_played(0)
    assert all(n >= 8 for n in episodes)
    for e in range(2):  # one world per 2 episodes, from episode 0 on; none shared, none held out
        assert len(played[e]) == -(-episodes[e] // 2)
        assert all(0 <= int(name.split(":")[2]) < HELD_OUT for name in played[e])
    assert not set(played[0]) & set(played[1])
    assert worlds_played(0)[0] == played and worlds_played(1)[0] != played


def test_a_new_world_per_env_needs_a_procedural_world_and_pedestrians_need_its_routes():
    from bevnav.errors import BevnavError
    from bevnav.task import EnvSpec

    with pytest.raises(BevnavError, match="new_world_every: needs a procedural world"):
        EnvSpec("square", new_world_every=3)
    with pytest.raises(BevnavError, match="only proc:lanes worlds have pedestrian routes, got 'proc:rooms:1'"):
        EnvSpec("proc:rooms:1", pedestrians=2, new_world_every=3)
    EnvSpec("proc:lanes:1", pedestrians=8, new_world_every=3)


def test_a_mix_of_worlds_gives_each_new_world_from_one_of_them_with_its_own_random_boxes():
    from bevnav.envs import make_vec_env
    from bevnav.envs.core import next_world
    from bevnav.sim.procedural import HELD_OUT

    env = make_vec_env("proc:field:0+square", num_envs=4, seed=0, new_world_every=1, max_steps=15)
    env.reset()
    w, seen = env.world, set()
    for _ in range(150):
        env.step(np.tile([-1.0, 1.0], (4, 1)))  # turning on the spot: every episode times out
        for e, sc in enumerate(w.scenarios):
            square = sc.name == "square"
            seen.add("square" if square else sc.name.split(":")[1])
            # Square-World places 4 random boxes an episode, the field none: each env its own count
            assert len(w.random_boxes(e)) == (4 if square else 0) == w.n_random[e]
            assert w.nb[e] == w.static_nb[e] + w.n_random[e] and w.static_nb[e] == len(sc.boxes)
    assert seen == {"square", "field"}
    assert w.num_random_boxes == 4
    # a single procedural world draws its next world from the stream as it did before mixes
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    assert next_world("proc:field:0", a).name == f"proc:field:{int(b.integers(HELD_OUT))}"
    # a mix's world that is not procedural is the world itself; an evaluation plays the mix's first
    assert next_world("lobby+square", np.random.default_rng(0)).name in ("lobby", "square")
    assert next_world("square+square", np.random.default_rng(0)) is next_world("square+square", a)  # loaded once
    assert env.env_spec.for_evaluation().world == "proc:field:0"


def test_a_mix_of_worlds_needs_new_world_every_and_no_pedestrians():
    from bevnav.errors import BevnavError, ScenarioError
    from bevnav.task import EnvSpec

    with pytest.raises(BevnavError, match="a mix of worlds .* needs new_world_every"):
        EnvSpec("proc:field:0+square")
    with pytest.raises(BevnavError, match="one procedural world with pedestrian routes"):
        EnvSpec("proc:lanes:0+square", pedestrians=4, new_world_every=1)
    with pytest.raises(ScenarioError, match="a mix of worlds is A\\+B"):
        EnvSpec("square+", new_world_every=1)
    EnvSpec("proc:clutter:0+proc:field:0+lobby", new_world_every=2)
    from bevnav.envs import make_vec_env

    with pytest.raises(ScenarioError, match="nope.toml: world: no such scenario file"):  # at once, not at its draw
        make_vec_env("proc:field:0+nope.toml", num_envs=1, new_world_every=1)


def test_pedestrians_walk_each_envs_new_world_on_its_own_routes():
    from bevnav.envs import make_vec_env
    from bevnav.sim.scenario import pedestrian_routes, select_pedestrians

    P = 8
    env = make_vec_env("proc:lanes:0", pedestrians=P, num_envs=3, seed=0, new_world_every=1, max_steps=20)
    env.reset(seed=0)
    w, seen = env.world, set()
    for step in range(70):  # 20-step episodes: a new world per env every episode
        env.step(np.tile([-1.0, 0.0], (3, 1)).astype(np.float32))  # the robots stand still
        for e, sc in enumerate(w.scenarios):
            seen.add(sc.name)
            routes, lens = pedestrian_routes(sc, select_pedestrians(sc, P))
            assert np.array_equal(w.crowd.route_len[e], lens)
            assert np.array_equal(w.crowd.routes[e, :, :routes.shape[1]], routes)
            # the sensor and collisions see the crowd where it walks, after the world's own cylinders
            assert w.nc[e] == len(sc.cylinders) + P and np.array_equal(w.cyls[e, :len(sc.cylinders)], sc.cylinders)
            assert np.array_equal(w.cyls[e, len(sc.cylinders):w.nc[e], :2], w.crowd.pos[e])
            assert w.n_caps[e] == w.n_static_caps[e] + w.num_random_boxes
        assert np.isfinite(w.crowd.pos).all()
    assert len(seen) >= 9  # 3 envs x 3 or more episodes
    # each env's pedestrians walked its own world's lanes: each stays within its world's bounds
    for e, sc in enumerate(w.scenarios):
        x0, x1, y0, y1 = sc.extent
        assert ((w.crowd.pos[e, :, 0] > x0) & (w.crowd.pos[e, :, 0] < x1) & (w.crowd.pos[e, :, 1] > y0)
                & (w.crowd.pos[e, :, 1] < y1)).all()
    env.close()


def test_a_frame_after_a_new_world_draws_that_world():
    from bevnav.envs import make_env

    env = make_env("proc:rooms:0", new_world_every=1, max_steps=3, render_mode="rgb_array", seed=0)
    env.reset()
    first = env.world.scenarios[0]
    env.render()
    for _ in range(3):
        env.step(np.array([-1.0, 0.0]))
    env.reset()
    assert env.world.scenarios[0] is not first
    frame = env.render()
    assert env.unwrapped._renderer.scenario is env.world.scenarios[0] and frame.ndim == 3
