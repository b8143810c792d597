"""A ROS map_server map (``map.yaml`` + its PGM/PNG image) as a scenario: ``make_env("map.yaml")``.

The YAML's keys are map_server's: ``image`` (relative to the YAML), ``resolution`` (m per
pixel), ``origin`` ([x, y, yaw] of the lower-left pixel; yaw must be 0), ``negate``,
``occupied_thresh`` and ``free_thresh`` (``mode: trinary``, the default; occupancy
p = (255 - value) / 255, or value / 255 with ``negate: 1``). A pixel is occupied when p >
occupied_thresh, free when p < free_thresh, unknown otherwise; occupied and unknown cells both
become obstacles (the robot is never sent where the map does not know it can go). Each run of
obstacle cells along a row, stacked over the rows it repeats in, is one box of ``height``.

An optional ``bevnav:`` table in the same YAML (map_server ignores keys it does not know) sets
what a map does not say: ``height`` (m, default 1.0), ``clearance`` (free space around the
robot's disc at a start or goal, default 0.2), ``goal_distance`` ([min, max], default [1, 1e9]),
``starts`` ([[x, y, yaw], ...]) and ``goals`` ([[x, y], ...]); without those, starts and goals
are drawn anywhere free with that clearance. It may also hold whole tables of the scenario
TOML's schema (:mod:`bevnav.sim.scenario`): ``spawn`` (replacing the keys above),
``random_boxes``, ``waypoint`` and ``pedestrian_group`` (pedestrian routes), so a map carries
a world's episodes and crowd. A malformed file is a one-line
:class:`~bevnav.errors.ScenarioError` naming the file and the key.

:func:`write_map` goes the other way: a scenario's obstacles as a map_server map with those
tables, so a world of bevnav's is a map for ``map_server``/``move_base``, and the round trip
(world -> map -> world) is tested against the world's own evaluation (docs/reference.md).
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from bevnav.errors import ScenarioError
from bevnav.robot.body import RobotConfig
from bevnav.sim.planner import GridMap

MAP_SUFFIXES = (".yaml", ".yml")
SIMPLE_KEYS = ("height", "clearance", "goal_distance", "starts", "goals")
TABLE_KEYS = ("spawn", "random_boxes", "waypoint", "pedestrian_group")  # passed to the scenario's schema


def _number(file: str, key: str, value, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(file, key, f"expected a number, got {value!r}")
    if positive and value <= 0:
        raise ScenarioError(file, key, f"must be positive, got {value!r}")
    return float(value)


def read_map_yaml(path: pathlib.Path) -> dict:
    """The YAML as a dict, with map_server's defaults; one-line errors for what is malformed."""
    import yaml

    file = path.name
    try:
        meta = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ScenarioError(file, "<file>", f"cannot read it ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(file, "<yaml>", f"not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(meta, dict):
        raise ScenarioError(file, "<yaml>", "expected a mapping of map_server keys")
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise ScenarioError(file, key, "missing required key")
    if not isinstance(meta["image"], str):
        raise ScenarioError(file, "image", f"expected a file name, got {meta['image']!r}")
    origin = meta["origin"]
    if not (isinstance(origin, list) and len(origin) == 3):
        raise ScenarioError(file, "origin", f"expected [x, y, yaw], got {origin!r}")
    out = {"image": meta["image"], "resolution": _number(file, "resolution", meta["resolution"], positive=True),
           "origin": [_number(file, "origin", v) for v in origin],
           "negate": meta.get("negate", 0), "occupied_thresh": meta.get("occupied_thresh", 0.65),
           "free_thresh": meta.get("free_thresh", 0.196), "mode": meta.get("mode", "trinary"),
           "bevnav": meta.get("bevnav") or {}}
    if abs(out["origin"][2]) > 1e-9:
        raise ScenarioError(file, "origin", f"a rotated map (yaw {out['origin'][2]}) is not supported; rotate the image")
    if out["negate"] not in (0, 1):
        raise ScenarioError(file, "negate", f"expected 0 or 1, got {out['negate']!r}")
    if out["mode"] != "trinary":
        raise ScenarioError(file, "mode", f"only trinary maps are supported, got {out['mode']!r}")
    occ = _number(file, "occupied_thresh", out["occupied_thresh"])
    free = _number(file, "free_thresh", out["free_thresh"])
    if not 0.0 <= free < occ <= 1.0:
        raise ScenarioError(file, "free_thresh", f"need 0 <= free_thresh < occupied_thresh <= 1, got {free}, {occ}")
    if not isinstance(out["bevnav"], dict):
        raise ScenarioError(file, "bevnav", "expected a mapping (height, clearance, goal_distance, starts, goals)")
    return out


def obstacle_cells(path: pathlib.Path, meta: dict) -> np.ndarray:
    """``(H, W)`` bool: the map's occupied or unknown pixels, row 0 at the top of the image."""
    import imageio.v3 as iio

    image = path.parent / meta["image"]
    try:
        pixels = np.asarray(iio.imread(image))
    except (OSError, ValueError) as exc:
        raise ScenarioError(path.name, "image", f"cannot read {meta['image']!r} ({exc})") from None
    if pixels.ndim == 3:  # RGB(A): map_server averages the colour channels
        pixels = pixels[..., :3].mean(axis=2)
    if pixels.ndim != 2 or pixels.size == 0:
        raise ScenarioError(path.name, "image", f"{meta['image']!r} is not a 2-D image")
    value = pixels.astype(np.float64) / (255.0 if pixels.max() > 1 else 1.0)
    p = value if meta["negate"] else 1.0 - value
    return ~(p < meta["free_thresh"])  # occupied (p > occupied_thresh) or unknown


def rectangles(cells: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Cover the True cells with axis-aligned rectangles ``(row0, row1, col0, col1)``
    (half-open): each row's runs, merged down while the next row has the same run."""
    done: list[tuple[int, int, int, int]] = []
    open_: dict[tuple[int, int], int] = {}  # (col0, col1) -> first row
    for r in range(cells.shape[0] + 1):
        runs = set()
        if r < cells.shape[0]:
            row = np.concatenate([[False], cells[r], [False]]).astype(np.int8)
            edges = np.flatnonzero(np.diff(row))
            runs = set(zip(edges[::2].tolist(), edges[1::2].tolist()))
        for run in list(open_):
            if run not in runs:
                done.append((open_.pop(run), r, *run))
        for run in runs:
            open_.setdefault(run, r)
    return done


def map_scenario_dict(path: pathlib.Path) -> dict:
    """The scenario tables (as a TOML file would give them) of a map_server map."""
    meta = read_map_yaml(path)
    cells = obstacle_cells(path, meta)
    res, (ox, oy, _) = meta["resolution"], meta["origin"]
    H, W = cells.shape
    extra = meta["bevnav"]
    unknown = set(extra) - set(SIMPLE_KEYS) - set(TABLE_KEYS)
    if unknown:
        raise ScenarioError(path.name, f"bevnav.{sorted(unknown)[0]}",
                            f"unknown key (expected {', '.join(SIMPLE_KEYS + TABLE_KEYS)})")
    height = extra.get("height", 1.0)
    boxes = []
    for r0, r1, c0, c1 in rectangles(cells):  # image rows run down from the top: y = oy + (H - row) * res
        x0, x1 = ox + c0 * res, ox + c1 * res
        y0, y1 = oy + (H - r1) * res, oy + (H - r0) * res
        boxes.append({"x": (x0 + x1) / 2, "y": (y0 + y1) / 2, "size": [x1 - x0, y1 - y0, height]})
    extent = [ox, ox + W * res, oy, oy + H * res]
    spawn = {"region": extent, "clearance": extra.get("clearance", 0.2),
             "goal_distance": extra.get("goal_distance", [1.0, 1e9])}
    for key in ("starts", "goals"):
        if key in extra:
            spawn[key] = extra[key]
    tables = {"meta": {"name": path.stem, "description": f"map_server map {path.name} ({W} x {H} cells of {res} m)"},
              "bounds": {"extent": extent}, "box": boxes, "spawn": spawn}
    tables.update({key: extra[key] for key in TABLE_KEYS if key in extra})  # checked by the scenario's schema
    return tables


def write_map(scenario, path: pathlib.Path, resolution: float = 0.05) -> pathlib.Path:
    """Write ``scenario``'s static obstacles (prisms that reach below the robot's 0.4 m) as a
    map_server map: ``path`` (YAML) and a PGM beside it, a pixel occupied (0) where a prism
    covers any of it (its centre within half a pixel of one), free (254) elsewhere. The
    ``bevnav:`` table keeps what a map cannot say: the prisms' tallest top as ``height`` (a
    map is flat), the scenario's ``spawn``, ``random_boxes`` and pedestrian routes. Returns
    the PGM's path."""
    import imageio.v3 as iio
    import yaml

    path = pathlib.Path(path)
    x0, x1, y0, y1 = scenario.extent
    grid = GridMap.from_prisms(scenario.extent, resolution, scenario.boxes, scenario.cylinders, resolution / 2,
                               RobotConfig().height)
    image = np.where(grid.blocked.T[::-1], 0, 254).astype(np.uint8)  # rows top (y max) down, columns x
    pgm = path.with_suffix(".pgm")
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(pgm, image, extension=".pgm")
    tops = np.concatenate([scenario.boxes[:, 6], scenario.cylinders[:, 4]])
    sp = scenario.spawn
    spawn = {"region": list(sp.region), "forbidden": np.asarray(sp.forbidden).tolist(), "yaw_range": list(sp.yaw_range),
             "clearance": sp.clearance, "goal_distance": list(sp.goal_distance), "max_tries": sp.max_tries,
             "start_yaw": sp.start_yaw}
    spawn.update({k: np.asarray(v).tolist() for k, v in (("starts", sp.starts), ("goals", sp.goals)) if v is not None})
    extra = {"height": float(tops.max()) if len(tops) else 1.0, "spawn": spawn}
    if scenario.random_boxes is not None:
        rb = scenario.random_boxes
        extra["random_boxes"] = {"count": rb.count, "size": list(rb.size), "yaw": rb.yaw, "region": list(rb.region),
                                 "min_dist_start": rb.min_dist_start, "min_dist_goal": rb.min_dist_goal}
    if scenario.pedestrian_groups:
        extra["waypoint"] = [{"id": k, "x": x, "y": y, "r": r} for k, (x, y, r) in scenario.waypoints.items()]
        extra["pedestrian_group"] = [{"x": g.x, "y": g.y, "n": g.n, "dx": g.dx, "dy": g.dy,
                                      "waypoints": list(g.waypoints)} for g in scenario.pedestrian_groups]
    meta = {"image": pgm.name, "resolution": resolution, "origin": [float(x0), float(y0), 0.0], "negate": 0,
            "occupied_thresh": 0.65, "free_thresh": 0.196, "mode": "trinary", "bevnav": extra}
    path.write_text(f"# {scenario.name} as a map_server map, written by bevnav (bevnav.sim.occupancy.write_map)\n"
                    + yaml.safe_dump(meta, sort_keys=False, default_flow_style=None))
    return pgm
