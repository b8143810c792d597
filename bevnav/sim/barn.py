"""BARN's obstacle fields as scenarios: ``make_env("barn:17")`` is world 17.

The Benchmark for Autonomous Robot Navigation (Perille et al. 2020; the BARN challenge,
Daffan/the-barn-challenge, MIT licence) is 300 fields of 0.075 m cylinders, 1 m tall, made by
cellular automata on a 30 x 30 grid of 0.15 m cells. ``bevnav/data/barn_worlds_0_199.json``
holds worlds 0-199 (their cylinders, the challenge's start, goal, 100 s limit and reference
path; ``shared/benchmarks/barn/README.md`` says what is what); worlds 200-299 are the
challenge's held-out ones and are not shipped.

Each world becomes a scenario with the world's cylinders (the two outer columns are the
corridor's side walls), one fixed start, (-2.25, 3.0) facing +y, and one fixed goal 10 m
ahead, (-2.25, 13.0), as the challenge runs it. Nothing else is added: the corridor is open
behind the start and beyond the field, as in the challenge's Gazebo worlds. The robot is
ours (the P3-DX, its disc or footprint, and its sensor), not the challenge's Jackal.
"""

from __future__ import annotations

import functools
import json
import math
import pathlib

from bevnav.errors import ScenarioError

DATA = pathlib.Path(__file__).resolve().parents[1] / "data" / "barn_worlds_0_199.json"
#: map extent around the field (x_min, x_max, y_min, y_max): the corridor is x -4.5 .. 0, the
#: field y 5 .. 9.5, the start at y 3 and the goal at y 13
EXTENT = (-6.5, 2.0, -1.5, 14.5)


@functools.cache
def barn_data() -> dict:
    """The shipped BARN worlds (parsed once)."""
    return json.loads(DATA.read_text())


def barn_ids() -> list[int]:
    """The world ids that ship with bevnav (0-199)."""
    return [w["id"] for w in barn_data()["worlds"]]


def barn_world(world_id: int) -> dict:
    """World ``world_id``'s record: ``id``, ``cylinders`` ([x, y] centres), ``path``."""
    worlds = {w["id"]: w for w in barn_data()["worlds"]}
    if world_id not in worlds:
        raise ScenarioError(f"barn:{world_id}", "world",
                            f"no such BARN world (shipped: {min(worlds)}-{max(worlds)}; 200-299 are held out)")
    return worlds[world_id]


def parse_barn_name(name: str) -> int:
    """``"barn:17"`` -> 17; anything else after ``barn:`` is a one-line :class:`ScenarioError`."""
    _, _, num = name.partition(":")
    if not num.isdigit():
        raise ScenarioError(name, "world", "a BARN world is barn:N with N a world id, e.g. barn:17")
    return int(num)


def barn_scenario_dict(name: str) -> dict:
    """The scenario tables (as a TOML file would give them) of BARN world ``barn:N``."""
    d = barn_data()
    world = barn_world(parse_barn_name(name))
    r, h = d["cylinder_radius"], d["cylinder_height"]
    x0, x1, y0, y1 = EXTENT
    return {
        "meta": {"name": name, "description": f"BARN world {world['id']} (the BARN challenge, MIT licence)",
                 "source": d["source"]},
        "bounds": {"extent": list(EXTENT)},
        "cylinder": [{"x": float(x), "y": float(y), "radius": r, "height": h} for x, y in world["cylinders"]],
        "spawn": {"region": [x0 + 0.2, x1 - 0.2, y0 + 0.2, y1 - 0.2], "starts": [list(d["start"])],
                  "start_yaw": "given", "goals": [list(d["goal"])], "clearance": 0.0, "max_tries": 1},
    }


def reference_path_length(world_id: int) -> float:
    """Length in metres of the challenge's polyline start -> reference path -> goal."""
    d = barn_data()
    pts = [d["start"][:2], *barn_world(world_id)["path"], d["goal"]]
    return sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))


def barn_score(success: bool, time_s: float, world_id: int) -> float:
    """The challenge's score of one episode: ``success * t_opt / clip(t, 2 t_opt, 8 t_opt)``,
    ``t_opt`` the reference path's length at 2 m/s."""
    t_opt = reference_path_length(world_id) / 2.0
    return float(success) * t_opt / min(max(time_s, 2.0 * t_opt), 8.0 * t_opt)
