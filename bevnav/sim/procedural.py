"""Seeded procedural worlds: ``make_env("proc:clutter:17")`` is world 17 of the clutter family.

A world is a function of its family and seed only (``numpy``'s generator seeded with both),
so ``proc:rooms:5`` is the same layout on every machine; train on some seeds, test on others
(:data:`HELD_OUT`). Every world is checked solvable for the 0.3 m disc before it is returned
(the env's own planner, :class:`~bevnav.sim.planner.GridMap`, on the obstacles inflated by the
radius and a margin); a draw that is not is made again, with 15 % less clutter after every
:data:`DRAWS_PER_DENSITY` draws, deterministically.

Families (:data:`FAMILIES`):

* ``clutter``: a BARN-like field. A corridor 4-5 m wide, walled on all sides, a field 4.5-8 m
  long of 1 m cylinders of radius 0.075 m on a 0.15 m lattice, grown by a cellular automaton
  (2-4 majority passes) from a random fill of 40-50 %, the way BARN's worlds are made (Perille
  et al. 2020, 30 x 30 cells). One
  fixed episode, as BARN runs it: the start 1 m before the field facing along the corridor,
  the goal 1.5 m beyond it.
* ``rooms``: 2 x 2, 2 x 3 or 3 x 2 rooms of 3-4.5 m, each inner wall with a door of 0.9-1.3 m
  or none (the doors always connect every room), and up to two pieces of furniture per room.
  Starts and goals drawn anywhere free, 3-12 m apart, so many goals lie in another room.
* ``pillars``: an 8-12 m hall with 6-20 pillars (0.3-0.6 m, 2 m tall) and 2-6 low obstacles
  (0.15-0.35 m tall, which a sensor looking ahead can miss close by). Starts and goals drawn
  anywhere free, 3-10 m apart.

* ``lanes``: a 9-14 x 7-10 m hall with 3-8 pillars and 4 pedestrian lanes, each two
  waypoints 4 m or more apart with a clear line between them (the social force model does not
  plan around obstacles), walked back and forth by 3 pedestrians
  (``--world proc:lanes:3 --pedestrians 8``; 12 at most, fewer where a crowded hall left room
  for fewer lanes). Starts and goals anywhere free, 3-10 m apart.
* ``field``: the clutter family's field in a corridor open at its far end, as BARN's is (1 m
  walls behind the start and along the sides up to the field's end, then open floor); the start
  2 m before the field, the goal 3.5 m past it. Past the field the camera sees nothing, which
  no other world shows it (docs/experiments.md, "Procedural worlds against BARN").

Mixes (:data:`MIXES`), for training on several families at once:

* ``mix``: ``proc:mix:N`` is ``proc:FAMILY:N`` with FAMILY the ``N % 3``-th of clutter, rooms
  and pillars, so a run with ``new_world_every`` meets the three static families.
* ``mix4``: the ``N % 4``-th of clutter, rooms, pillars and field: ``mix`` and BARN's open far
  side.
"""

from __future__ import annotations

import math

import numpy as np

from bevnav.errors import ScenarioError
from bevnav.sim.geometry import clearance as distances
from bevnav.sim.geometry import wall_box
from bevnav.sim.planner import GridMap

FAMILIES = ("clutter", "rooms", "pillars", "lanes", "field")
#: ``proc:MIX:N`` is world N of family ``MIXES[MIX][N % len(MIXES[MIX])]``: static families, mixed
MIXES = {"mix": ("clutter", "rooms", "pillars"), "mix4": ("clutter", "rooms", "pillars", "field")}
#: the families whose worlds have pedestrian routes (``--pedestrians`` with ``--new-world-every``)
CROWD_FAMILIES = ("lanes",)
#: seeds kept out of training for testing: ``proc:FAMILY:N`` with N >= 1_000_000
HELD_OUT = 1_000_000
WALL = {"thickness": 0.15, "height": 2.0}
ROBOT_RADIUS, ROBOT_HEIGHT = 0.3, 0.4  # the disc the solvability check inflates by (RobotConfig's)
CHECK_MARGIN = 0.05  # extra clearance the check asks for (m)
CHECK_RESOLUTION = 0.05  # grid cell of the check (m): BARN's gaps are a few cells of 0.15 m
MAX_REDRAWS = 30
LANES, LANE_WALKERS = 4, 3  # lanes of a lanes world, pedestrians walking each (at most 12 in all)
LANE_CLEARANCE = 0.6  # m between a lane's line and any obstacle: a pedestrian's 0.3 m and room to pass
#: draws made at the drawn density before each thinning by 15 %: unsolvable draws are redrawn
#: mostly at their own density, so the fields stay about as dense as BARN's
DRAWS_PER_DENSITY = 4
FIELD_Y = 2.0  # m: where a clutter field begins (y) as _clutter_field draws it; the start stands at y = 1


def parse_proc_name(name: str) -> tuple[str, int]:
    """``"proc:rooms:5"`` -> ``("rooms", 5)``; anything else is a one-line :class:`ScenarioError`."""
    parts = name.split(":")
    if len(parts) != 3 or parts[1] not in FAMILIES + tuple(MIXES) or not parts[2].isdigit():
        raise ScenarioError(name, "world", f"a procedural world is proc:FAMILY:SEED, FAMILY one of "
                                           f"{', '.join(FAMILIES + tuple(MIXES))}, e.g. proc:clutter:17")
    return parts[1], int(parts[2])


def mix_family(mix: str, seed: int) -> str:
    """The family of world ``proc:MIX:SEED``, e.g. ``mix_family("mix4", 7) == "field"``."""
    return MIXES[mix][seed % len(MIXES[mix])]


def procedural_scenario_dict(name: str) -> dict:
    """The scenario tables (as a TOML file would give them) of world ``proc:FAMILY:SEED``."""
    family, seed = parse_proc_name(name)
    if family in MIXES:
        return procedural_scenario_dict(f"proc:{mix_family(family, seed)}:{seed}")
    make = {"clutter": _clutter, "rooms": _rooms, "pillars": _pillars, "lanes": _lanes, "field": _field}[family]
    for attempt in range(MAX_REDRAWS):
        rng = np.random.default_rng([seed, FAMILIES.index(family), attempt])
        tables = make(rng, sparser=0.85 ** (attempt // DRAWS_PER_DENSITY))
        if _solvable(tables):
            held = " (a held-out seed)" if seed >= HELD_OUT else ""
            tables["meta"] = {"name": name, "description": f"procedural {family} world, seed {seed}{held}"
                                                           + (f", draw {attempt + 1}" if attempt else "")}
            return tables
    raise ScenarioError(name, "world", f"no solvable draw in {MAX_REDRAWS} tries")  # not seen for any seed tested


# ------------------------------------------------------------------------------------------
def _walls_around(x0: float, x1: float, y0: float, y1: float) -> list[dict]:
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    return [{"x1": a[0], "y1": a[1], "x2": b[0], "y2": b[1], **WALL} for a, b in zip(corners, corners[1:] + corners[:1])]


def _clutter_field(rng: np.random.Generator, sparser: float) -> tuple[float, float, list[dict]]:
    """A BARN-like field: ``(width, length, cylinders)``, the field from y = :data:`FIELD_Y` on,
    centred on x = 0."""
    width, length = rng.uniform(4.0, 5.0), rng.uniform(4.5, 8.0)
    cell = 0.15  # BARN's lattice: one 0.075 m cylinder per filled cell, so filled blobs are solid
    nx, ny = int(width // cell) - 4, int(length // cell)  # keep two cells free along each side wall
    grid = rng.random((nx, ny)) < rng.uniform(0.40, 0.50) * sparser
    for _ in range(int(rng.integers(2, 5))):  # cellular-automaton smoothing: blobs and open channels
        padded = np.pad(grid, 1).astype(np.int64)
        count = sum(padded[1 + di:1 + di + nx, 1 + dj:1 + dj + ny] for di in (-1, 0, 1) for dj in (-1, 0, 1))
        grid = count >= 5
    x_left, y_field = -width / 2 + cell * 2.5, FIELD_Y
    cyl = [{"x": float(x_left + i * cell), "y": float(y_field + (j + 0.5) * cell), "radius": 0.075, "height": 1.0}
           for i, j in zip(*np.nonzero(grid))]
    return width, length, cyl


def _clutter(rng: np.random.Generator, sparser: float = 1.0) -> dict:
    width, length, cyl = _clutter_field(rng, sparser)
    y_goal = FIELD_Y + length + 1.5
    extent = [-width / 2 - 0.5, width / 2 + 0.5, -0.5, y_goal + 1.5]
    return {
        "bounds": {"extent": extent},
        "wall": _walls_around(-width / 2, width / 2, 0.0, y_goal + 1.0),
        "cylinder": cyl,
        "spawn": {"region": [-width / 2 + 0.4, width / 2 - 0.4, 0.4, y_goal + 0.6], "starts": [[0.0, 1.0, math.pi / 2]],
                  "start_yaw": "given", "goals": [[0.0, y_goal]], "clearance": 0.0, "max_tries": 1},
    }


def _field(rng: np.random.Generator, sparser: float = 1.0) -> dict:
    """A clutter field in a corridor open at its far end, as BARN's are: walls 1 m tall behind
    the start and along both sides up to the field's end, then nothing (the camera sees an
    empty cloud past the field, which BARN shows and the closed ``clutter`` corridor never
    does). The start 2 m before the field, the goal 3.5 m past it, BARN's distances."""
    width, length, cyl = _clutter_field(rng, sparser)
    shift = 1.0  # the field from y = 3 m: the start at 1 m is 2 m before it
    cyl = [dict(c, y=c["y"] + shift) for c in cyl]
    y_end = FIELD_Y + shift + length
    low = {"thickness": WALL["thickness"], "height": 1.0}
    x0, x1 = -width / 2, width / 2
    walls = [{"x1": x0, "y1": y_end, "x2": x0, "y2": 0.0, **low}, {"x1": x0, "y1": 0.0, "x2": x1, "y2": 0.0, **low},
             {"x1": x1, "y1": 0.0, "x2": x1, "y2": y_end, **low}]
    y_goal = y_end + 3.5
    extent = [x0 - 2.5, x1 + 2.5, -0.5, y_goal + 3.0]
    return {
        "bounds": {"extent": extent},
        "wall": walls,
        "cylinder": cyl,
        "spawn": {"region": [extent[0] + 0.4, extent[1] - 0.4, 0.4, extent[3] - 0.4], "starts": [[0.0, 1.0, math.pi / 2]],
                  "start_yaw": "given", "goals": [[0.0, y_goal]], "clearance": 0.0, "max_tries": 1},
    }


def _rooms(rng: np.random.Generator, sparser: float = 1.0) -> dict:
    rows, cols = [(2, 2), (2, 3), (3, 2)][int(rng.integers(3))]
    xs = np.concatenate([[0.0], np.cumsum(rng.uniform(3.0, 4.5, cols))])
    ys = np.concatenate([[0.0], np.cumsum(rng.uniform(3.0, 4.5, rows))])
    walls = _walls_around(xs[0], xs[-1], ys[0], ys[-1])
    doors = _spanning_doors(rng, rows, cols)
    # an inner wall between rooms (r, c) and its neighbour: vertical at xs[c + 1] or horizontal at ys[r + 1]
    for pair in _neighbour_pairs(rows, cols):
        (r, c), (_, c2) = pair
        if c2 != c:  # vertical wall at x = xs[c + 1], from ys[r] to ys[r + 1]
            a, b, fixed, vertical = ys[r], ys[r + 1], xs[c + 1], True
        else:
            a, b, fixed, vertical = xs[c], xs[c + 1], ys[r + 1], False
        walls += _wall_with_door(rng, a, b, fixed, vertical, pair in doors)
    boxes = []
    for r in range(rows):
        for c in range(cols):
            for _ in range(int(rng.integers(0, 3) * min(1.0, sparser + 0.3))):
                sx, sy = rng.uniform(0.4, 1.0, 2)
                # 0.8 m from the room's walls: the disc passes behind, so no pocket is walled in
                x = rng.uniform(xs[c] + 0.8 + sx / 2, xs[c + 1] - 0.8 - sx / 2)
                y = rng.uniform(ys[r] + 0.8 + sy / 2, ys[r + 1] - 0.8 - sy / 2)
                boxes.append({"x": float(x), "y": float(y), "yaw": float(rng.uniform(0, math.pi)),
                              "size": [float(sx), float(sy), float(rng.uniform(0.4, 1.0))]})
    rooms = [{"name": f"room {r},{c}", "region": [float(xs[c]), float(xs[c + 1]), float(ys[r]), float(ys[r + 1])]}
             for r in range(rows) for c in range(cols)]
    return {
        "bounds": {"extent": [xs[0] - 0.5, xs[-1] + 0.5, ys[0] - 0.5, ys[-1] + 0.5]},
        "wall": walls, "box": boxes, "room": rooms,
        "spawn": {"region": [xs[0] + 0.4, xs[-1] - 0.4, ys[0] + 0.4, ys[-1] - 0.4], "goal_distance": [3.0, 12.0],
                  "clearance": 0.1},
    }


def _spanning_doors(rng: np.random.Generator, rows: int, cols: int) -> set:
    """Pairs of neighbouring rooms joined by a door: a random spanning tree (every room reachable)
    plus each other wall with probability 0.3."""
    rooms = [(r, c) for r in range(rows) for c in range(cols)]
    pairs = _neighbour_pairs(rows, cols)
    order = rng.permutation(len(pairs))
    parent = {room: room for room in rooms}

    def root(x):
        while parent[x] != x:
            x = parent[x]
        return x

    doors = set()
    for k in order:  # Kruskal on random weights
        a, b = pairs[k]
        if root(a) != root(b):
            parent[root(a)] = root(b)
            doors.add(pairs[k])
        elif rng.random() < 0.3:
            doors.add(pairs[k])
    return doors


def _neighbour_pairs(rows: int, cols: int) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Each room with its right-hand and upper neighbour, row by row: the inner walls, in order."""
    return [((r, c), (r + dr, c + dc)) for r in range(rows) for c in range(cols) for dr, dc in ((0, 1), (1, 0))
            if r + dr < rows and c + dc < cols]


def _wall_with_door(rng, a: float, b: float, fixed: float, vertical: bool, door: bool) -> list[dict]:
    """The wall from ``a`` to ``b`` along one axis at ``fixed`` on the other, with a door gap."""
    spans = [(a, b)]
    if door:
        w = rng.uniform(0.9, 1.3)
        lo = rng.uniform(a + 0.3, b - 0.3 - w)
        spans = [(a, lo), (lo + w, b)]
    out = []
    for s, e in spans:
        if e - s > 0.05:
            p, q = ((fixed, s), (fixed, e)) if vertical else ((s, fixed), (e, fixed))
            out.append({"x1": float(p[0]), "y1": float(p[1]), "x2": float(q[0]), "y2": float(q[1]), **WALL})
    return out


def _pillars(rng: np.random.Generator, sparser: float = 1.0) -> dict:
    sx, sy = rng.uniform(8.0, 12.0, 2)
    boxes = []
    for _ in range(int(rng.integers(6, 21) * sparser)):
        s = rng.uniform(0.3, 0.6)
        boxes.append({"x": float(rng.uniform(0.5, sx - 0.5)), "y": float(rng.uniform(0.5, sy - 0.5)),
                      "yaw": float(rng.uniform(0, math.pi / 2)), "size": [float(s), float(s), 2.0]})
    for _ in range(int(rng.integers(2, 7) * sparser)):
        a, b = rng.uniform(0.3, 0.8, 2)
        boxes.append({"x": float(rng.uniform(0.8, sx - 0.8)), "y": float(rng.uniform(0.8, sy - 0.8)),
                      "yaw": float(rng.uniform(0, math.pi)), "size": [float(a), float(b), float(rng.uniform(0.15, 0.35))]})
    return {
        "bounds": {"extent": [-0.5, sx + 0.5, -0.5, sy + 0.5]},
        "wall": _walls_around(0.0, sx, 0.0, sy), "box": boxes,
        "spawn": {"region": [0.4, sx - 0.4, 0.4, sy - 0.4], "goal_distance": [3.0, 10.0], "clearance": 0.1},
    }


# ------------------------------------------------------------------------------------------
def _lanes(rng: np.random.Generator, sparser: float = 1.0) -> dict:
    sx, sy = rng.uniform(9.0, 14.0), rng.uniform(7.0, 10.0)
    boxes = []
    for _ in range(int(rng.integers(3, 9) * sparser)):
        s = rng.uniform(0.3, 0.6)
        boxes.append({"x": float(rng.uniform(1.0, sx - 1.0)), "y": float(rng.uniform(1.0, sy - 1.0)),
                      "yaw": float(rng.uniform(0, math.pi / 2)), "size": [float(s), float(s), 2.0]})
    tables = {"bounds": {"extent": [-0.5, sx + 0.5, -0.5, sy + 0.5]},
              "wall": _walls_around(0.0, sx, 0.0, sy), "box": boxes,
              "spawn": {"region": [0.4, sx - 0.4, 0.4, sy - 0.4], "goal_distance": [3.0, 10.0], "clearance": 0.1}}
    prisms = _prisms(tables)  # what the lanes' lines must keep clear of
    waypoints, groups = [], []
    for _ in range(200):  # draw lanes until 4 have a clear line; a crowded hall may keep fewer
        if len(groups) == LANES:
            break
        a, b = rng.uniform([1.5, 1.5], [sx - 1.5, sy - 1.5], (2, 2))  # a cluster of 3 fits off the walls
        if math.dist(a, b) >= 4.0 and _clear_line(prisms, a, b, LANE_CLEARANCE):
            k = len(groups)
            waypoints += [{"id": f"lane{k}_a", "x": float(a[0]), "y": float(a[1]), "r": 0.5},
                          {"id": f"lane{k}_b", "x": float(b[0]), "y": float(b[1]), "r": 0.5}]
            groups.append({"x": float(a[0]), "y": float(a[1]), "n": LANE_WALKERS, "dx": 1.6, "dy": 1.6,
                           "waypoints": [f"lane{k}_a", f"lane{k}_b"]})
    return {**tables, "waypoint": waypoints, "pedestrian_group": groups}


def _clear_line(prisms: tuple[np.ndarray, np.ndarray], a, b, clearance: float) -> bool:
    """No prism of ``prisms`` (:func:`_prisms`' boxes and cylinders) within ``clearance`` of the
    segment a-b (sampled every 0.1 m)."""
    boxes, cyls = prisms
    n = max(2, int(math.dist(a, b) / 0.1) + 1)
    pts = np.linspace(a, b, n)[None]
    d = distances(pts, boxes[None], np.array([len(boxes)]), cyls[None], np.array([len(cyls)]), ROBOT_HEIGHT)
    return bool(d.min() >= clearance)


def _solvable(tables: dict) -> bool:
    """Every room or region reachable: for a fixed episode, a path from its start to its goal;
    otherwise every free cell of the spawn region in one connected piece (so any drawn start
    reaches any drawn goal), on the grid inflated by the disc's radius and :data:`CHECK_MARGIN`."""
    boxes, cyls = _prisms(tables)
    grid = GridMap.from_prisms(tables["bounds"]["extent"], CHECK_RESOLUTION, boxes, cyls,
                               ROBOT_RADIUS + CHECK_MARGIN, ROBOT_HEIGHT)
    sp = tables["spawn"]
    if "starts" in sp and "goals" in sp:
        return all(math.isfinite(grid.path_length(s[:2], g)) for s in sp["starts"] for g in sp["goals"])
    return _one_free_piece(grid, sp["region"])


def _prisms(tables: dict) -> tuple[np.ndarray, np.ndarray]:
    """The generated tables' boxes (walls included) and cylinders as prism rows
    (:data:`~bevnav.sim.scenario.BOX_COLS`, ``CYL_COLS``; every prism here stands on the floor).
    Read here (walls by the loader's own :func:`~bevnav.sim.geometry.wall_box`), not through
    :func:`~bevnav.sim.scenario.scenario_from_dict`, which loads this module: the generator stays
    below the scenario loader."""
    boxes = [wall_box(w["x1"], w["y1"], w["x2"], w["y2"], w["thickness"], 0.0, w["height"]) for w in tables.get("wall", [])]
    boxes += [[b["x"], b["y"], b["yaw"], b["size"][0] / 2, b["size"][1] / 2, 0.0, b["size"][2]]
              for b in tables.get("box", [])]
    cyls = [[c["x"], c["y"], c["radius"], 0.0, c["height"]] for c in tables.get("cylinder", [])]
    return np.asarray(boxes, np.float64).reshape(-1, 7), np.asarray(cyls, np.float64).reshape(-1, 5)


def _one_free_piece(grid, region) -> bool:
    from scipy import ndimage

    x0, x1, y0, y1 = region
    i0, j0 = grid.cell(x0, y0)
    i1, j1 = grid.cell(x1, y1)
    free = ~grid.blocked[max(i0, 0):i1 + 1, max(j0, 0):j1 + 1]
    _, pieces = ndimage.label(free, structure=np.ones((3, 3)))
    return pieces == 1  # a pocket walled in by furniture would hold starts or goals that nothing reaches
