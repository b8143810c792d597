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
are drawn anywhere free with that clearance. A malformed file is a one-line
:class:`~bevnav.errors.ScenarioError` naming the file and the key.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from bevnav.errors import ScenarioError

MAP_SUFFIXES = (".yaml", ".yml")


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
    unknown = set(extra) - {"height", "clearance", "goal_distance", "starts", "goals"}
    if unknown:
        raise ScenarioError(path.name, f"bevnav.{sorted(unknown)[0]}",
                            "unknown key (expected height, clearance, goal_distance, starts, goals)")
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
    return {"meta": {"name": path.stem, "description": f"map_server map {path.name} ({W} x {H} cells of {res} m)"},
            "bounds": {"extent": extent}, "box": boxes, "spawn": spawn}
