"""BARN's worlds in the simulator (``barn:N``), the challenge's score, ``bevnav eval --benchmark
barn``, and fixed starts keeping the heading they were written with."""

import json
import math

import numpy as np
import pytest

from bevnav.errors import BevnavError, ScenarioError
from bevnav.sim.barn import barn_data, barn_score, barn_world, reference_path_length
from bevnav.sim.scenario import load_scenario


def test_a_barn_world_is_its_cylinders_with_the_challenges_start_and_goal():
    import bevnav

    sc = load_scenario("barn:17")
    cyl = barn_world(17)["cylinders"]
    assert sc.cylinders.shape == (len(cyl), 5) and np.allclose(sc.cylinders[:, :2], cyl)
    assert np.allclose(sc.cylinders[:, 2:], [0.075, 0.0, 1.0])  # radius, z0, z1
    env = bevnav.make_env("barn:17", seed=0, max_steps=1000)
    obs, _ = env.reset()
    pose = env.unwrapped.core.world.pose[0]
    assert np.allclose(pose, barn_data()["start"])  # facing +y, as the challenge starts
    assert obs["goal"][0] == pytest.approx(10.0) and abs(obs["goal"][1]) < 0.01  # 10 m straight ahead
    env.close()


@pytest.mark.parametrize("name, msg", [("barn:abc", "a BARN world is barn:N"),
                                       ("barn:250", "no such BARN world (shipped: 0-199; 200-299 are held out)")])
def test_a_bad_barn_name_is_a_one_line_error(name, msg):
    with pytest.raises(ScenarioError, match=msg.replace("(", r"\(").replace(")", r"\)")):
        load_scenario(name)


def test_barn_score_is_the_challenges():
    t_opt = reference_path_length(0) / 2.0
    assert reference_path_length(0) > 10.0  # start -> reference path -> goal, never shorter than the 10 m gap
    assert barn_score(True, 0.5 * t_opt, 0) == pytest.approx(0.5)  # faster than 2 t_opt is clipped there
    assert barn_score(True, 4.0 * t_opt, 0) == pytest.approx(0.25)
    assert barn_score(True, 100.0 * t_opt, 0) == pytest.approx(0.125)
    assert barn_score(False, 3.0 * t_opt, 0) == 0.0


def test_barn_worlds_spec():
    from bevnav.worldsets import parse_worlds

    assert parse_worlds("0-3,17") == [0, 1, 2, 3, 17]
    with pytest.raises(BevnavError, match="BARN world 200 is not shipped"):
        parse_worlds("199-250")
    with pytest.raises(BevnavError, match="expected ids and ranges"):
        parse_worlds("a-b")


def test_eval_benchmark_barn_reports_rates_scores_and_every_world(tmp_path, capsys):
    from bevnav.cli import main

    out = tmp_path / "barn.json"
    assert main(["eval", "--scripted", "--benchmark", "barn", "--worlds", "0,5", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["benchmark"] == "barn" and report["worlds"] == [0, 5] and report["collision_model"] == "footprint"
    rows = report["per_world"]
    assert [r["world"] for r in rows] == [0, 5]
    for r in rows:  # every episode ends one way, within the challenge's 100 s
        assert r["success"] + r["collision"] + r["timeout"] == 1 and 0 < r["time_s"] <= 100.0
        assert r["score"] == pytest.approx(barn_score(r["success"], r["time_s"], r["world"]), abs=1e-4)
    m = report["metrics"]
    assert m["sr"] + m["collision_rate"] + m["timeout_rate"] == pytest.approx(1.0)
    assert m["sr_ci"][0] <= m["sr"] <= m["sr_ci"][1]
    assert main(["eval", "--scripted", "--benchmark", "barn", "--worlds", "300"]) == 2
    assert "BARN world 300 is not shipped" in capsys.readouterr().err


FIXED_STARTS = """
[bounds]
extent = [-6.0, 6.0, -6.0, 6.0]
[spawn]
region = [-4.0, 4.0, -4.0, 4.0]
starts = [[1.0, -2.0, 1.25]]
goal_distance = [1.0, 6.0]
"""


def test_a_fixed_start_keeps_the_heading_it_was_written_with(tmp_path):
    import bevnav

    world = tmp_path / "fixed.toml"
    world.write_text(FIXED_STARTS)
    for seed in range(3):
        env = bevnav.make_env(str(world), seed=seed)
        env.reset()
        assert np.allclose(env.unwrapped.core.world.pose[0], [1.0, -2.0, 1.25])
        env.close()
    world.write_text(FIXED_STARTS.replace("[spawn]", '[spawn]\nstart_yaw = "random"'))
    yaws = set()
    for seed in range(3):  # drawn from yaw_range instead
        env = bevnav.make_env(str(world), seed=seed)
        env.reset()
        yaws.add(round(float(env.unwrapped.core.world.pose[0, 2]), 6))
        env.close()
    assert len(yaws) == 3 and 1.25 not in yaws
    world.write_text(FIXED_STARTS.replace("[spawn]", '[spawn]\nstart_yaw = "sideways"'))
    with pytest.raises(ScenarioError, match='spawn.start_yaw: expected "given" or "random"'):
        load_scenario(world)


def test_lobby_keeps_the_headings_its_reproduced_episode_sets_were_drawn_with():
    sp = load_scenario("lobby").spawn
    assert sp.start_yaw == "random" and sp.starts is not None
    assert load_scenario("square").spawn.starts is None and not math.isnan(load_scenario("square").spawn.yaw_range[0])


def test_eval_benchmark_proc_plays_one_episode_in_each_held_out_world(tmp_path):
    from bevnav.cli import main

    out = tmp_path / "proc.json"
    assert main(["eval", "--planner", "dwa", "--benchmark", "proc:pillars", "--worlds", "0-2", "--collision", "disc",
                 "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["benchmark"] == "proc:pillars" and report["num_worlds"] == 3 and report["max_steps"] == 500
    assert [r["world"] for r in report["per_world"]] == [f"proc:pillars:{1_000_000 + i}" for i in range(3)]
    m = report["metrics"]
    assert m["sr"] + m["collision_rate"] + m["timeout_rate"] == pytest.approx(1.0) and "score" not in m
    assert all(r["success"] + r["collision"] + r["timeout"] == 1 for r in report["per_world"])
    # --max-steps: another limit than the set's own
    assert main(["eval", "--planner", "dwa", "--benchmark", "proc:pillars", "--worlds", "0-1", "--collision", "disc",
                 "--max-steps", "20", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["max_steps"] == 20 and all(r["time_s"] <= 2.0 for r in report["per_world"])


def test_a_rooms_world_set_reports_sr_where_the_goal_lies_in_another_room(tmp_path):
    from bevnav.cli import main
    from bevnav.sim.scenario import load_scenario
    from bevnav.worldsets import other_room

    out = tmp_path / "rooms.json"
    assert main(["eval", "--planner", "dwa", "--benchmark", "proc:rooms", "--worlds", "0-5", "--collision", "disc",
                 "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    rows, m = report["per_world"], report["metrics"]
    assert all(r["other_room"] in (True, False) for r in rows)
    apart = [r for r in rows if r["other_room"]]
    assert apart and m["other_room_worlds"] == len(apart)
    assert m["sr_other_room"] == pytest.approx(sum(r["success"] for r in apart) / len(apart))
    sc = load_scenario(rows[0]["world"])  # the flag itself: rooms' centres, and two points of one room
    (x0, x1, y0, y1), (u0, u1, v0, v1) = sc.rooms[:2]
    a, b = ((x0 + x1) / 2, (y0 + y1) / 2), ((u0 + u1) / 2, (v0 + v1) / 2)
    assert other_room(rows[0]["world"], a, b) and not other_room(rows[0]["world"], a, (x0 + 0.1, y1 - 0.1))
    assert other_room("proc:pillars:7", a, b) is None  # no rooms, no flag


def test_worlds_played_in_one_batch_play_the_episodes_they_play_alone():
    from dataclasses import asdict

    from bevnav.evaluate import open_any_policy
    from bevnav.worldsets import HELD_OUT, play_once, play_worlds

    planner = open_any_policy("dwa")  # acts on each env's cloud alone: batching cannot round it differently
    # more worlds than envs (an env that finished takes the next world), of more than one family
    worlds = ["barn:3", "barn:40", f"proc:rooms:{HELD_OUT + 2}", "barn:41", f"proc:pillars:{HELD_OUT}"]
    spec = planner.env.for_evaluation(world=worlds[0], max_steps=60, collision="footprint")
    alone = [asdict(play_once(planner, spec.replace(world=w))) for w in worlds]
    batched = [asdict(e) for e in play_worlds(planner, spec, worlds, batch=2)]
    assert [e["goal"] for e in batched] == [e["goal"] for e in alone]
    assert batched == alone


def test_a_stochastic_world_set_samples_the_same_actions_on_a_rerun():
    import pathlib

    from bevnav.worldsets import evaluate_worlds

    tiny = pathlib.Path(__file__).parent / "data" / "tiny_goal_ahead.pt"
    runs = [evaluate_worlds(tiny, "proc:pillars", [0, 1], deterministic=False) for _ in range(2)]
    assert runs[0]["deterministic"] is False and runs[0]["per_world"] == runs[1]["per_world"]
    mean = evaluate_worlds(tiny, "proc:pillars", [0, 1])
    assert mean["deterministic"] is True
    assert [r["path_length"] for r in mean["per_world"]] != [r["path_length"] for r in runs[0]["per_world"]]


def test_world_rows_say_how_far_from_the_goal_an_episode_ended_and_timeouts_tell_stalls():
    import pathlib

    import numpy as np

    from bevnav.sim.scenario import load_scenario
    from bevnav.worldsets import STALL_SHARE, evaluate_worlds, timeouts

    tiny = pathlib.Path(__file__).parent / "data" / "tiny_goal_ahead.pt"
    report = evaluate_worlds(tiny, "barn", [0, 1], max_steps=20)  # 2 s: far from the goal, 10 m ahead
    rows = report["per_world"]
    assert all(r["timeout"] for r in rows)
    spawn = load_scenario("barn:0").spawn
    goal, start = spawn.goals[0][:2], spawn.starts[0][:2]
    # at most 1 m/s for 2 s: between 8 and 10.x m left of the 10 m
    assert all(np.linalg.norm(goal - start) - 2.1 <= r["goal_distance"] <= np.linalg.norm(goal - start) + 0.5
               for r in rows)
    assert all(0.0 <= r["stopped_share"] <= 1.0 for r in rows)
    assert report["metrics"]["timeout_goal_distance_median"] == np.median([r["goal_distance"] for r in rows])
    stalled = {"timeout": True, "stopped_share": STALL_SHARE + 0.1, "goal_distance": 4.0}
    wandered = {"timeout": True, "stopped_share": 0.0, "goal_distance": 2.0}
    reached = {"timeout": False, "stopped_share": 1.0, "goal_distance": 0.1}
    assert timeouts([stalled, wandered, reached]) == {"timeout_stalled_share": 0.5, "timeout_goal_distance_median": 3.0}
    assert timeouts([reached]) == {}
