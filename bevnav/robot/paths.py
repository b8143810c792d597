"""Paths as polylines ``(K, 2)``: their length, the segment a robot is on, and the lookahead
point a local policy is sent to (pure pursuit). numpy only: the simulator's planner
(:mod:`bevnav.sim.planner`) makes the paths, the env and the ROS node follow them."""

from __future__ import annotations

import math

import numpy as np


def nearest_segment(path: np.ndarray, xy, first: int = 0) -> tuple[int, float]:
    """The segment of ``path`` ``(K, 2)`` from index ``first`` on that lies nearest ``xy``, and
    the distance to it: ``(i, d)`` for the segment ``path[i]`` -> ``path[i + 1]``."""
    a, b = path[first:-1], path[first + 1:]
    ab = b - a
    t = np.clip(((xy - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
    d = np.hypot(*(a + t[:, None] * ab - xy).T)
    i = int(np.argmin(d))
    return first + i, float(d[i])


def _projection(path: np.ndarray, xy, segment: int) -> np.ndarray:
    """The point of segment ``path[segment]`` -> ``path[segment + 1]`` nearest ``xy``."""
    a, b = path[segment], path[segment + 1]
    ab = b - a
    return a + ab * float(np.clip(np.dot(xy - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))


def point_along(path: np.ndarray, xy, segment: int, ahead: float, visible=None) -> np.ndarray:
    """The point ``ahead`` metres along ``path`` from ``xy``'s projection onto its segment
    ``segment`` (the path's end when it is nearer): a pure-pursuit lookahead point.

    ``visible(a, b)``: whether the straight way from ``a`` to ``b`` is free. Given, a point past
    a corner of the path counts only if the way to it from ``xy`` is, else the corner is the
    point: a follower aiming past a door's corner would cut it and clip the frame."""
    here, left = _projection(path, xy, segment), ahead
    for k in range(segment + 1, len(path)):
        step = math.hypot(*(path[k] - here))
        if step >= left:
            p = here + (path[k] - here) * (left / step)
            return p if visible is None or k == segment + 1 or visible(xy, p) else path[k - 1].copy()
        if visible is not None and k > segment + 1 and not visible(xy, path[k]):
            return path[k - 1].copy()
        here, left = path[k], left - step
    return path[-1].copy()


def remaining_length(path: np.ndarray, xy, first: int = 0) -> float:
    """How far ``xy`` is from the end of ``path`` going along it: to its projection onto the
    nearest segment from index ``first`` on, then along the path to its end (the distance a
    robot that follows the path still has to go; :func:`nearest_segment`'s search)."""
    seg, off = nearest_segment(path, xy, first)
    return off + math.hypot(*(path[seg + 1] - _projection(path, xy, seg))) + polyline_length(path[seg + 1:])


def polyline_length(pts: np.ndarray) -> float:
    """Length of the polyline through ``pts`` ``(K, 2)``, its segments summed in order."""
    total = 0.0
    for a, b in zip(pts[:-1], pts[1:]):
        total += math.hypot(b[0] - a[0], b[1] - a[1])
    return total
