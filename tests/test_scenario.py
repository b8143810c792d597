"""Scenario files: built-ins load; each kind of error names file, key and reason."""

import numpy as np
import pytest

from bevnav.errors import ScenarioError
from bevnav.sim.scenario import load_scenario, pedestrian_routes, select_pedestrians
from bevnav.sim.spawn import Spawner
from tests.conftest import OPEN_WORLD


def test_builtin_worlds_match_their_sources():
    sq = load_scenario("square")
    assert len(sq.boxes) >= 15 and sq.random_boxes.count == 4 and sq.random_boxes.size == (0.5, 0.4, 0.3)
    lb = load_scenario("lobby")
    assert len(lb.boxes) == 79 and lb.max_pedestrians == 34 and lb.spawn.starts.shape == (19, 3)


def write(tmp_path, text, name="bad.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("edit, key, reason", [
    (lambda t: t.replace("thickness = 0.2", "thikness = 0.2"), "wall[0].thikness", "unknown key"),
    (lambda t: t.replace("thickness = 0.2", "thickness = -0.2"), "wall[0].thickness", "must be positive"),
    (lambda t: t + "[[box]]\nx = 1.0\ny = 1.0\nsize = [0.5, -0.4, 0.3]\n", "box[0].size", "sizes must be positive"),
    (lambda t: t.replace("[spawn]", "[spwn]"), "spwn", "unknown table"),
    (lambda t: t + "[[waypoint]]\nid = 'a'\nx = 0.0\ny = 0.0\nr = 1.0\n[[pedestrian_group]]\nx = 0.0\ny = 0.0\nn = 2\n"
               "waypoints = ['a', 'zz']\n", "pedestrian_group[0].waypoints[1]", "unknown waypoint id 'zz'"),
    (lambda t: t.replace("height = 1.0", "height = 'tall'"), "wall[0].height", "expected a finite number"),
    (lambda t: t.replace("region = [-4.0, 4.0, -4.0, 4.0]", "region = [4.0, -4.0, -4.0, 4.0]"), "spawn.region",
     "min < max"),
    (lambda t: t + "oops = [", "<toml>", "not valid TOML"),
    (lambda t: t + "[[room]]\nname = 'hall'\nregion = [1.0, 0.0, 0.0, 1.0]\n", "room[0].region", "min < max"),
])
def test_malformed_scenario_raises_scenario_error_naming_file_key_and_reason(tmp_path, edit, key, reason):
    p = write(tmp_path, edit(OPEN_WORLD))
    with pytest.raises(ScenarioError) as ei:
        load_scenario(p)
    assert ei.value.file == "bad.toml" and ei.value.key == key and reason in ei.value.reason
    assert str(ei.value).startswith(f"bad.toml: {key}: ")


def test_missing_file_is_a_scenario_error():
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario("no_such_world")


def test_impossible_spawn_raises_after_max_tries(tmp_path):
    text = OPEN_WORLD.replace("goal_distance = [1.0, 6.0]", "goal_distance = [50.0, 60.0]\nmax_tries = 20")
    sc = load_scenario(write(tmp_path, text))
    with pytest.raises(ScenarioError, match="no feasible start/goal") as ei:
        Spawner(sc, 0.3, 0.4).sample(np.random.default_rng(0))
    assert ei.value.key == "spawn"


def test_start_inside_an_obstacle_is_rejected(tmp_path):
    text = OPEN_WORLD + "starts = [[0.0, 5.0, 0.0]]\n"  # appended to [spawn]: on the wall
    text = text.replace("[spawn]\n", "[spawn]\nstarts = [[0.0, 5.0, 0.0]]\n").rsplit("starts", 1)[0]
    sc = load_scenario(write(tmp_path, text))
    with pytest.raises(ScenarioError) as ei:
        Spawner(sc, 0.3, 0.4)
    assert ei.value.key == "spawn.starts[0]"


def test_too_many_pedestrians_is_a_scenario_error():
    sc = load_scenario("lobby")
    with pytest.raises(ScenarioError, match="asked for 35"):
        select_pedestrians(sc, 35)


def test_pedestrian_selection_is_deterministic_round_robin_and_nested():
    sc = load_scenario("lobby")
    five, ten = select_pedestrians(sc, 5), select_pedestrians(sc, 10)
    assert five == ten[:5] and len({g for g, _ in five}) == 5
    routes, lens = pedestrian_routes(sc, ten)
    assert routes.shape[0] == 10 and np.all(lens >= 2)


def test_spawned_episode_respects_rules():
    sc = load_scenario("square")
    sp = Spawner(sc, 0.3, 0.4)
    rng = np.random.default_rng(0)
    for _ in range(20):
        ep = sp.sample(rng)
        for b in ep.boxes:
            assert np.hypot(*(b[:2] - ep.start[:2])) >= 1.5 and np.hypot(*(b[:2] - ep.goal)) >= 1.5
        assert sp._valid_point(*ep.start[:2]) and sp._valid_point(*ep.goal)
        assert ep.optimal_path_length >= np.hypot(*(ep.goal - ep.start[:2])) - 1e-9


def test_rooms_name_areas_and_a_point_is_in_the_first_room_that_holds_it(tmp_path):
    rooms = "[[room]]\nname = 'west'\nregion = [-4.0, 0.0, -4.0, 4.0]\n[[room]]\nregion = [0.0, 4.0, -4.0, 4.0]\n"
    sc = load_scenario(write(tmp_path, OPEN_WORLD + rooms))
    assert sc.room_names == ["west", "room[1]"] and sc.rooms.shape == (2, 4)
    assert (sc.room_of(-1.0, 2.0), sc.room_of(0.0, 0.0), sc.room_of(3.0, -1.0), sc.room_of(5.0, 0.0)) == (0, 0, 1, None)
    assert len(load_scenario(write(tmp_path, OPEN_WORLD)).rooms) == 0
