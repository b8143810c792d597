"""Scenario files: the static geometry of a world and the rules of its episodes, in TOML.

A scenario is plain data. Built-in ones live in ``bevnav/sim/scenarios/`` (``square``,
``lobby``); a user passes the path of their own file. Every shape is a vertical prism
(2.5D): a wall segment with a thickness, an oriented box or a cylinder, each spanning
``z0 .. z0 + height`` above the floor. Example (all tables but ``[meta]`` optional)::

    [meta]
    name = "corridor"
    [bounds]
    extent = [-1.0, 11.0, -2.0, 2.0]          # x_min, x_max, y_min, y_max (map, planner, render)
    [[wall]]
    x1 = 0.0  y1 = 1.5  x2 = 10.0  y2 = 1.5  thickness = 0.15  height = 2.0
    [[box]]
    x = 5.0  y = 0.0  yaw = 0.3  size = [0.5, 0.4, 0.3]   # z0 = 0 by default
    [[cylinder]]
    x = 7.0  y = -0.5  radius = 0.2  height = 1.0
    [random_boxes]                             # moved every episode
    count = 2  size = [0.5, 0.4, 0.3]  region = [1, 9, -1, 1]  min_dist_start = 1.5  min_dist_goal = 1.5
    [spawn]
    region = [0.5, 9.5, -1.0, 1.0]  goal_distance = [3.0, 9.0]  clearance = 0.1
    # or fixed poses: starts = [[x, y, yaw], ...] (start_yaw = "random" draws yaw_range instead
    # of the written yaw), goals = [[x, y], ...]
    [[waypoint]]
    id = "a"  x = 1.0  y = 0.0  r = 0.5
    [[pedestrian_group]]
    x = 1.0  y = 0.0  n = 2  dx = 0.5  dy = 0.5  waypoints = ["a", "b"]
    [[room]]                                   # named areas, for reports ("goal in another room")
    name = "hall"  region = [0.0, 10.0, -1.5, 1.5]

Any unknown key, wrong type, negative size or dangling waypoint reference raises
:class:`~bevnav.errors.ScenarioError` naming the file, the key and the reason.
"""

from __future__ import annotations

import math
import pathlib
import tomllib
from dataclasses import dataclass, field

import numpy as np

from bevnav.errors import ScenarioError
from bevnav.sim.barn import barn_scenario_dict
from bevnav.sim.geometry import wall_box
from bevnav.sim.occupancy import map_scenario_dict
from bevnav.sim.procedural import procedural_scenario_dict

SCENARIO_DIR = pathlib.Path(__file__).parent / "scenarios"

# Column layout of the prism arrays used everywhere in bevnav.sim.
BOX_COLS = ("cx", "cy", "yaw", "hx", "hy", "z0", "z1")  # oriented box, half extents hx, hy
CYL_COLS = ("cx", "cy", "r", "z0", "z1")


@dataclass(frozen=True)
class RandomBoxes:
    """Boxes re-placed each episode, at least ``min_dist_*`` from the start and the goal."""

    count: int
    size: tuple[float, float, float]
    yaw: float | None  # None: uniform random yaw
    region: tuple[float, float, float, float]
    min_dist_start: float
    min_dist_goal: float


@dataclass(frozen=True)
class Spawn:
    """How starts and goals are drawn (see :mod:`bevnav.sim.spawn`)."""

    region: tuple[float, float, float, float]
    forbidden: np.ndarray  # (K, 4) rectangles x_min, x_max, y_min, y_max; strictly inside = invalid
    starts: np.ndarray | None  # (S, 3) fixed start poses x, y, yaw, or None for uniform starts
    yaw_range: tuple[float, float]  # headings drawn for uniform starts (and for fixed ones with start_yaw "random")
    clearance: float  # free space required between the footprint and any obstacle
    goal_distance: tuple[float, float]  # straight-line start-goal distance range
    max_tries: int
    #: a fixed start's heading: "given" (its yaw, the default) or "random" (drawn from
    #: yaw_range, as the built-in Lobby-World's episode sets were made)
    start_yaw: str = "given"
    goals: np.ndarray | None = None  # (G, 2) fixed goals x, y (one drawn per episode), or None: drawn in region


@dataclass(frozen=True)
class PedestrianGroup:
    """PEDSIM agent cluster: ``n`` agents placed in a dx x dy rectangle, looping ``waypoints``."""

    x: float
    y: float
    n: int
    dx: float
    dy: float
    waypoints: tuple[str, ...]


@dataclass
class Scenario:
    """A loaded, validated scenario. Prism arrays use :data:`BOX_COLS` / :data:`CYL_COLS`."""

    name: str
    file: str
    extent: tuple[float, float, float, float]
    boxes: np.ndarray  # (N, 7) static boxes, walls included
    cylinders: np.ndarray  # (M, 5) static cylinders
    box_names: list[str]
    cylinder_names: list[str]
    spawn: Spawn
    random_boxes: RandomBoxes | None = None
    waypoints: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    pedestrian_groups: list[PedestrianGroup] = field(default_factory=list)
    description: str = ""
    rooms: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # (R, 4) x_min, x_max, y_min, y_max
    room_names: list[str] = field(default_factory=list)

    @property
    def max_pedestrians(self) -> int:
        return sum(g.n for g in self.pedestrian_groups)

    def room_of(self, x: float, y: float) -> int | None:
        """The index of the first ``[[room]]`` whose region holds (x, y), or None (no room there)."""
        r = self.rooms
        inside = np.nonzero((r[:, 0] <= x) & (x <= r[:, 1]) & (r[:, 2] <= y) & (y <= r[:, 3]))[0]
        return int(inside[0]) if len(inside) else None


# --------------------------------------------------------------------------------------
# Schema: key -> (kind, required, default). kinds: float, int, str, bool, vec2/3/4, rects,
# poses, strs, floatnone ("random" or a number).
# --------------------------------------------------------------------------------------
_SCHEMA: dict[str, dict[str, tuple[str, bool, object]]] = {
    "meta": {"name": ("str", False, None), "description": ("str", False, ""), "source": ("str", False, "")},
    "bounds": {"extent": ("vec4", True, None)},
    "wall": {"name": ("str", False, ""), "x1": ("float", True, None), "y1": ("float", True, None),
             "x2": ("float", True, None), "y2": ("float", True, None), "thickness": ("pos", True, None),
             "height": ("pos", True, None), "z0": ("nonneg", False, 0.0)},
    "box": {"name": ("str", False, ""), "x": ("float", True, None), "y": ("float", True, None),
            "yaw": ("float", False, 0.0), "size": ("size3", True, None), "z0": ("nonneg", False, 0.0)},
    "cylinder": {"name": ("str", False, ""), "x": ("float", True, None), "y": ("float", True, None),
                 "radius": ("pos", True, None), "height": ("pos", True, None), "z0": ("nonneg", False, 0.0)},
    "random_boxes": {"count": ("count", True, None), "size": ("size3", True, None),
                     "yaw": ("floatnone", False, 0.0), "region": ("vec4", True, None),
                     "min_dist_start": ("nonneg", False, 1.5), "min_dist_goal": ("nonneg", False, 1.5)},
    "spawn": {"region": ("vec4", True, None), "forbidden": ("rects", False, []), "starts": ("poses", False, None),
              "yaw_range": ("vec2", False, [-math.pi, math.pi]), "clearance": ("nonneg", False, 0.1),
              "goal_distance": ("vec2", False, [1.0, 1e9]), "max_tries": ("count", False, 1000),
              "start_yaw": ("yawmode", False, "given"), "goals": ("points", False, None)},
    "waypoint": {"id": ("str", True, None), "x": ("float", True, None), "y": ("float", True, None),
                 "r": ("pos", True, None)},
    "pedestrian_group": {"x": ("float", True, None), "y": ("float", True, None), "n": ("count", True, None),
                         "dx": ("nonneg", False, 0.0), "dy": ("nonneg", False, 0.0), "waypoints": ("strs", True, None)},
    "room": {"name": ("str", False, ""), "region": ("vec4", True, None)},
}
_ARRAYS = {"wall", "box", "cylinder", "waypoint", "pedestrian_group", "room"}


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check(file: str, key: str, kind: str, v):
    """Validate one value; return it converted. Raises ScenarioError naming file and key."""
    def bad(reason: str):
        raise ScenarioError(file, key, f"{reason}, got {v!r}")

    if kind == "str":
        return v if isinstance(v, str) else bad("expected a string")
    if kind == "float":
        return float(v) if _is_num(v) else bad("expected a finite number")
    if kind in ("pos", "nonneg"):
        if not _is_num(v):
            bad("expected a finite number")
        if kind == "pos" and v <= 0:
            bad("must be positive")
        if kind == "nonneg" and v < 0:
            bad("must not be negative")
        return float(v)
    if kind == "count":
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            bad("expected a non-negative integer")
        return v
    if kind == "floatnone":
        if v == "random":
            return None
        return float(v) if _is_num(v) else bad('expected a number or "random"')
    if kind in ("vec2", "vec4", "size3"):
        n = {"vec2": 2, "vec4": 4, "size3": 3}[kind]
        if not (isinstance(v, list) and len(v) == n and all(_is_num(x) for x in v)):
            bad(f"expected a list of {n} finite numbers")
        if kind == "size3" and min(v) <= 0:
            bad("sizes must be positive")
        if kind == "vec4" and (v[0] >= v[1] or v[2] >= v[3]):
            bad("expected [x_min, x_max, y_min, y_max] with min < max")
        if kind == "vec2" and v[0] > v[1]:
            bad("expected [min, max] with min <= max")
        return [float(x) for x in v]
    if kind == "yawmode":
        return v if v in ("given", "random") else bad('expected "given" or "random"')
    if kind in ("rects", "poses", "points"):
        n = {"rects": 4, "poses": 3, "points": 2}[kind]
        if not (isinstance(v, list) and all(isinstance(r, list) and len(r) == n and all(_is_num(x) for x in r)
                                            for r in v)):
            bad(f"expected a list of [{', '.join({4: ['x_min', 'x_max', 'y_min', 'y_max'], 3: ['x', 'y', 'yaw'], 2: ['x', 'y']}[n])}] lists")
        return np.asarray(v, dtype=np.float64).reshape(-1, n)
    if kind == "strs":
        if not (isinstance(v, list) and v and all(isinstance(s, str) for s in v)):
            bad("expected a non-empty list of strings")
        return tuple(v)
    raise AssertionError(kind)


def _table(file: str, name: str, raw: dict, kind: str | None = None) -> dict:
    schema = _SCHEMA[kind or name]
    if not isinstance(raw, dict):
        raise ScenarioError(file, name, f"expected a table, got {type(raw).__name__}")
    for k in raw:
        if k not in schema:
            raise ScenarioError(file, f"{name}.{k}", f"unknown key (expected one of: {', '.join(schema)})")
    out = {}
    for k, (kind, required, default) in schema.items():
        if k in raw:
            out[k] = _check(file, f"{name}.{k}", kind, raw[k])
        elif required:
            raise ScenarioError(file, f"{name}.{k}", "missing required key")
        else:
            out[k] = _check(file, f"{name}.{k}", kind, default) if default is not None else None
    return out


#: joins the worlds of a training mix, e.g. ``proc:field:0+square`` (with ``new_world_every``:
#: each new world is one of them, drawn uniformly; a procedural one with a fresh seed)
MIX_SEPARATOR = "+"


def world_members(world) -> list:
    """The worlds of a mix ``"A+B+..."``, or ``[world]`` for one world (a scenario file whose
    name holds a ``+`` is one world); an empty member is a one-line :class:`ScenarioError`."""
    if not isinstance(world, str) or MIX_SEPARATOR not in world or pathlib.Path(world).exists():
        return [world]
    members = world.split(MIX_SEPARATOR)
    if not all(m.strip() for m in members):
        raise ScenarioError(world, "world", f"a mix of worlds is A{MIX_SEPARATOR}B, e.g. proc:field:0+square")
    return [m.strip() for m in members]


def resolve_path(world: str | pathlib.Path) -> pathlib.Path:
    """``"square"`` / ``"lobby"`` -> the built-in file; anything else is a path (``barn:N``
    names are built by :func:`load_scenario`, not read from a file)."""
    p = pathlib.Path(world)
    if p.suffix != ".toml" and (SCENARIO_DIR / f"{world}.toml").exists():
        return SCENARIO_DIR / f"{world}.toml"
    if not p.exists():
        builtin = ", ".join(sorted(f.stem for f in SCENARIO_DIR.glob("*.toml")))
        raise ScenarioError(str(world), "world", f"no such scenario file (built-in worlds: {builtin})")
    return p


def load_scenario(world: str | pathlib.Path) -> Scenario:
    """Load and validate a scenario by built-in name (``square``, ``lobby``, ``barn:N`` for BARN
    world N: :mod:`bevnav.sim.barn`, ``proc:FAMILY:SEED`` for a procedural world:
    :mod:`bevnav.sim.procedural`) or path: a scenario TOML, or a ROS map_server map's YAML
    (:mod:`bevnav.sim.occupancy`). A mix ``A+B`` (:func:`world_members`) loads its first world."""
    if len(members := world_members(world)) > 1:
        return load_scenario(members[0])
    if isinstance(world, str) and world.startswith("barn:"):
        return scenario_from_dict(barn_scenario_dict(world), world, pathlib.Path(world))
    if isinstance(world, str) and world.startswith("proc:"):
        return scenario_from_dict(procedural_scenario_dict(world), world, pathlib.Path(world.replace(":", "-")))
    path = resolve_path(world)
    if path.suffix.lower() in (".yaml", ".yml"):  # a ROS map_server map
        return scenario_from_dict(map_scenario_dict(path), path.name, path)
    file = path.name
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(file, "<toml>", f"not valid TOML ({exc})") from None
    return scenario_from_dict(raw, file, path)


def scenario_from_dict(raw: dict, file: str, path: pathlib.Path) -> Scenario:
    """Validate a scenario's tables (a parsed TOML file, or one built in code) into a
    :class:`Scenario`; ``file`` names it in errors, ``path`` gives its default name."""
    for k in raw:
        if k not in _SCHEMA:
            raise ScenarioError(file, k, f"unknown table (expected one of: {', '.join(_SCHEMA)})")
    tabs: dict[str, object] = {}
    for name in _SCHEMA:
        if name in _ARRAYS:
            items = raw.get(name, [])
            if not isinstance(items, list):
                raise ScenarioError(file, name, f"expected an array of tables [[{name}]]")
            tabs[name] = [_table(file, f"{name}[{i}]", it, name) for i, it in enumerate(items)]
        elif name in raw:
            tabs[name] = _table(file, name, raw[name])
    if "spawn" not in tabs:
        raise ScenarioError(file, "spawn", "missing required table [spawn]")
    if "bounds" not in tabs:
        raise ScenarioError(file, "bounds", "missing required table [bounds]")
    meta = tabs.get("meta") or {"name": None, "description": ""}

    boxes, box_names, cyls, cyl_names = [], [], [], []
    for i, w in enumerate(tabs["wall"]):
        if (w["x1"], w["y1"]) == (w["x2"], w["y2"]):
            raise ScenarioError(file, f"wall[{i}]", "wall has zero length (x1, y1) == (x2, y2)")
        boxes.append(wall_box(w["x1"], w["y1"], w["x2"], w["y2"], w["thickness"], w["z0"], w["height"]))
        box_names.append(w["name"] or f"wall[{i}]")
    for i, b in enumerate(tabs["box"]):
        sx, sy, sz = b["size"]
        boxes.append([b["x"], b["y"], b["yaw"], sx / 2, sy / 2, b["z0"], b["z0"] + sz])
        box_names.append(b["name"] or f"box[{i}]")
    for i, c in enumerate(tabs["cylinder"]):
        cyls.append([c["x"], c["y"], c["radius"], c["z0"], c["z0"] + c["height"]])
        cyl_names.append(c["name"] or f"cylinder[{i}]")

    sp = tabs["spawn"]
    spawn = Spawn(region=tuple(sp["region"]), forbidden=sp["forbidden"], starts=sp["starts"],
                  yaw_range=tuple(sp["yaw_range"]), clearance=sp["clearance"],
                  goal_distance=tuple(sp["goal_distance"]), max_tries=max(1, sp["max_tries"]),
                  start_yaw=sp["start_yaw"], goals=sp["goals"])
    rb = None
    if "random_boxes" in tabs:
        r = tabs["random_boxes"]
        rb = RandomBoxes(count=r["count"], size=tuple(r["size"]), yaw=r["yaw"], region=tuple(r["region"]),
                         min_dist_start=r["min_dist_start"], min_dist_goal=r["min_dist_goal"])

    waypoints: dict[str, tuple[float, float, float]] = {}
    for i, w in enumerate(tabs["waypoint"]):
        if w["id"] in waypoints:
            raise ScenarioError(file, f"waypoint[{i}].id", f"duplicate waypoint id {w['id']!r}")
        waypoints[w["id"]] = (w["x"], w["y"], w["r"])
    groups = []
    for i, g in enumerate(tabs["pedestrian_group"]):
        for j, wid in enumerate(g["waypoints"]):
            if wid not in waypoints:
                raise ScenarioError(file, f"pedestrian_group[{i}].waypoints[{j}]",
                                    f"unknown waypoint id {wid!r} (defined: {', '.join(waypoints) or 'none'})")
        groups.append(PedestrianGroup(**g))

    return Scenario(
        name=meta["name"] or path.stem, file=str(path), extent=tuple(tabs["bounds"]["extent"]),
        boxes=np.asarray(boxes, dtype=np.float64).reshape(-1, 7),
        cylinders=np.asarray(cyls, dtype=np.float64).reshape(-1, 5),
        box_names=box_names, cylinder_names=cyl_names, spawn=spawn, random_boxes=rb,
        waypoints=waypoints, pedestrian_groups=groups, description=meta.get("description") or "",
        rooms=np.asarray([r["region"] for r in tabs["room"]], dtype=np.float64).reshape(-1, 4),
        room_names=[r["name"] or f"room[{i}]" for i, r in enumerate(tabs["room"])],
    )


def select_pedestrians(scenario: Scenario, n: int) -> list[tuple[int, int]]:
    """Pick ``n`` pedestrians deterministically: round-robin over the groups.

    Returns ``(group index, member index)`` pairs. Round-robin spreads a small crowd over
    every route (5 pedestrians in the lobby walk 5 different routes) and a larger ``n``
    always contains the smaller one's agents.
    """
    if n < 0 or n > scenario.max_pedestrians:
        raise ScenarioError(scenario.file, "pedestrians",
                            f"asked for {n}, the scenario defines {scenario.max_pedestrians} (0..{scenario.max_pedestrians})")
    picked: list[tuple[int, int]] = []
    member = 0
    while len(picked) < n:
        for gi, g in enumerate(scenario.pedestrian_groups):
            if member < g.n and len(picked) < n:
                picked.append((gi, member))
        member += 1
    return picked


def pedestrian_routes(scenario: Scenario, picked: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """Routes of the picked pedestrians, padded: ``(P, W, 3)`` waypoints (x, y, r) and ``(P,)`` lengths."""
    routes = [[scenario.waypoints[w] for w in scenario.pedestrian_groups[g].waypoints] for g, _ in picked]
    wmax = max((len(r) for r in routes), default=1)
    arr = np.zeros((len(routes), wmax, 3))
    for i, r in enumerate(routes):
        arr[i, : len(r)] = r
    return arr, np.asarray([len(r) for r in routes], dtype=np.int64)
