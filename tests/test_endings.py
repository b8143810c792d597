"""How episodes end: the ending of each episode, the pooled shares, and the report's section."""

from __future__ import annotations

from bevnav.reproduce import Row, Table
from bevnav.reproduce.endings import BLIND, SEEN, ending_counts, ending_lines, ending_rows, episode_ending
from bevnav.reproduce.report import endings_section

PAPER = {"sr": 0.9, "velocity": 0.7, "spl": 0.8, "reward": 60.0}


def ep(success=False, collision=False, hit="absent", bearing=None, seen="absent", since=None):
    e = {"success": success, "collision": collision, "timeout": not (success or collision)}
    if hit != "absent":
        e["collided_with"] = hit
        e["collision_bearing"] = bearing
    if seen != "absent":
        e["collision_pedestrian_seen"] = seen
        e["collision_pedestrian_steps_since_seen"] = since
    return e


def test_each_episode_ends_one_way_and_an_older_collision_is_not_recorded():
    assert episode_ending(ep(success=True, hit=None)) == "success"
    assert episode_ending(ep(collision=True, hit="static")) == "static"
    assert episode_ending(ep(collision=True, hit="box")) == "box"
    assert episode_ending(ep(collision=True, hit="pedestrian")) == "pedestrian"
    assert episode_ending(ep(collision=True)) == "collision, not recorded"  # a report before collided_with
    assert episode_ending(ep(collision=True, hit=None)) == "collision, not recorded"
    assert episode_ending(ep(hit=None)) == "timeout"


def test_shares_pool_the_seeds_episodes_and_drop_endings_nobody_had():
    s0 = {"episodes": [ep(success=True, hit=None), ep(collision=True, hit="static"), ep(hit=None)]}
    s1 = {"episodes": [ep(success=True, hit=None), ep(success=True, hit=None),
                       ep(collision=True, hit="pedestrian", bearing=-120.0), ep(collision=True, hit="static")]}
    assert ending_counts([s0, s1]) == {"success": 3, "static": 2, "pedestrian": 1, "timeout": 1, BLIND: 1}
    rows = ending_rows([("lobby", 5, "bevnav"), ("lobby", 5, "sac-b")], [{0: s0, 1: s1}, {}])
    assert [(label, seeds) for label, seeds, _ in rows] == [(("lobby", 5, "bevnav"), 2)]  # sac-b: no evaluation
    lines = ending_lines(rows, "t/endings.png")
    assert lines[1] == "## How episodes end"
    header = next(line for line in lines if line.startswith("| world"))
    assert header == ("| world | pedestrians | method | seeds | episodes | success | wall / object | pedestrian | "
                      "timeout | pedestrian hits outside the FOV |")
    assert "| lobby | 5 | bevnav | 2 | 7 | 0.43 | 0.29 | 0.14 | 0.14 | 1.00 |" in lines  # 3/7, 2/7, 1/7, 1/7; 1 of 1
    assert lines[-1] == "![how episodes end](t/endings.png)"
    old = {"episodes": [ep(collision=True)]}  # what it hit not recorded: a column of its own
    assert "collision (what: not recorded)" in ending_lines(ending_rows([("square", 0, "x")], [{0: old}]))[5]
    assert ending_lines([]) == []


def test_a_pedestrian_hit_counts_as_blind_only_beyond_half_the_sensors_field_of_view():
    import math

    from bevnav.sim.sensors import get_sensor

    half = math.degrees(get_sensor("d435").hfov) / 2  # about 42.5 deg
    hits = [ep(collision=True, hit="pedestrian", bearing=b) for b in (0.0, half - 1, -(half + 1), 180.0)]
    hits.append(ep(collision=True, hit="static", bearing=170.0))  # a wall behind: not a pedestrian
    counts = ending_counts([{"sensor": "d435", "episodes": hits}])
    assert counts["pedestrian"] == 4 and counts[BLIND] == 2
    assert ending_counts([{"episodes": hits}])[BLIND] == 2  # an older report without "sensor": the default d435


def test_a_report_gets_the_section_and_a_figure_per_setting(tmp_path):
    table = Table("tiny", "tiny", [Row("bevnav", "square", 0, PAPER), Row("sac-b", "square", 0, PAPER)])
    evals = [{0: {"episodes": [ep(success=True, hit=None), ep(collision=True, hit="box")]}},
             {0: {"episodes": [ep(hit=None), ep(hit=None)]}}]
    lines = endings_section(table, evals, "disc", tmp_path / "tiny", "tiny")
    assert "| square | 0 | bevnav | 1 | 2 | 0.50 | 0.50 | 0.00 |" in lines  # success, random box, timeout
    assert "| square | 0 | sac-b | 1 | 2 | 0.00 | 0.00 | 1.00 |" in lines
    assert (tmp_path / "tiny" / "endings.png").stat().st_size > 0
    assert endings_section(table, [{}, {}], "disc", tmp_path / "none", "none") == []


def test_pedestrian_hits_say_whether_the_policy_had_seen_that_pedestrian_over_those_that_record_it():
    new = {"episodes": [ep(collision=True, hit="pedestrian", bearing=90.0, seen=False),
                        ep(collision=True, hit="pedestrian", bearing=10.0, seen=True, since=1),
                        ep(collision=True, hit="pedestrian", bearing=100.0, seen=True, since=7),
                        ep(collision=True, hit="pedestrian", bearing=95.0, seen=True, since=12),
                        ep(collision=True, hit="static", bearing=0.0)]}
    older = {"episodes": [ep(collision=True, hit="pedestrian", bearing=0.0)]}  # before the field: not counted
    counts = ending_counts([new, older])
    assert counts["pedestrian"] == 5 and counts[BLIND] == 3
    assert (counts[SEEN["never"]], counts[SEEN["last"]], counts[SEEN["earlier"]]) == (1, 1, 2)
    lines = ending_lines(ending_rows([("lobby", 20, "bevnav"), ("lobby", 20, "sac-b")], [{0: new, 1: older}, {0: older}]))
    header = next(line for line in lines if line.startswith("| world"))
    assert header.endswith("| pedestrian hits outside the FOV | pedestrian hits never seen | pedestrian hits in the "
                           "last view | pedestrian hits seen only earlier |")
    # bevnav: 6 episodes, 5 on pedestrians (3 outside the FOV), 4 of them record it: 1, 1 and 2 of 4
    assert "| lobby | 20 | bevnav | 2 | 6 | 0.00 | 0.17 | 0.83 | 0.60 | 0.25 | 0.25 | 0.50 |" in lines
    assert "| lobby | 20 | sac-b | 1 | 1 | 0.00 | 0.00 | 1.00 | 0.00 | – | – | – |" in lines
    # no report records it: no such columns
    assert "never seen" not in "".join(ending_lines(ending_rows([("lobby", 20, "x")], [{0: older}])))
