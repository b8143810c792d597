"""Shortest collision-free path length on the static map (for SPL and spawn feasibility).

The map is an occupancy grid of the scenario's prisms (those low enough to hit the robot)
inflated by the robot radius: a cell is blocked when its centre lies within ``inflate`` of
an obstacle. A* on the grid with a 16-connected neighbourhood (moves of (1,0), (1,1) and
(2,1) cells), then greedy line-of-sight shortcuts along the path (any-angle smoothing), so the
length is close to the true Euclidean shortest path (tested against an analytic case); when
the straight segment between start and goal is free, its exact length is returned.
Written in numba: SciPy and scikit-image offer only 8-connected grid paths.
"""

from __future__ import annotations

import functools
import heapq
import math
from dataclasses import dataclass

import numpy as np
from bevnav.jit import njit

from bevnav.robot.paths import polyline_length


#: guide paths (:meth:`GridMap.guide_path`): a cell nearer than GUIDE_MARGIN (m, beyond the
#: robot's radius) to an obstacle costs up to 1 + GUIDE_WEIGHT times a free one to cross
GUIDE_MARGIN, GUIDE_WEIGHT = 0.3, 4.0

# 16-connected moves
_MOVES = np.array([(1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1),
                   (2, 1), (1, 2), (-1, 2), (-2, 1), (-2, -1), (-1, -2), (1, -2), (2, -1)], np.int64)


@dataclass
class GridMap:
    """Blocked cells of an inflated occupancy grid. Cell (i, j) has centre
    (x0 + (i + 0.5) res, y0 + (j + 0.5) res)."""

    blocked: np.ndarray  # (NX, NY) bool
    x0: float
    y0: float
    res: float

    @classmethod
    def from_prisms(cls, extent, res, boxes, cyls, inflate, max_z0) -> "GridMap":
        """The grid of ``extent`` at ``res`` with every cell closer than ``inflate`` to a prism
        (bottom below ``max_z0``) blocked. Each prism marks only the cells of its bounding
        square, so the cost grows with the obstacles' area, not cells x obstacles."""
        x0, x1, y0, y1 = extent
        nx, ny = int(math.ceil((x1 - x0) / res)), int(math.ceil((y1 - y0) / res))
        empty = cls(blocked=np.zeros((nx, ny), bool), x0=x0, y0=y0, res=res)
        return empty.with_prisms(np.asarray(boxes, np.float64), np.asarray(cyls, np.float64), inflate, max_z0)

    def with_prisms(self, boxes, cyls, inflate, max_z0) -> "GridMap":
        """A copy with more obstacles (e.g. the episode's random boxes) rasterised in."""
        blocked = self.blocked.copy()
        if len(boxes) or len(cyls):
            _add_prisms(blocked, self.x0, self.y0, self.res, boxes.reshape(-1, 7), cyls.reshape(-1, 5),
                        inflate, max_z0)
        return GridMap(blocked=blocked, x0=self.x0, y0=self.y0, res=self.res)

    def cell(self, x, y) -> tuple[int, int]:
        return int((x - self.x0) // self.res), int((y - self.y0) // self.res)

    def is_free(self, x, y) -> bool:
        i, j = self.cell(x, y)
        nx, ny = self.blocked.shape
        return 0 <= i < nx and 0 <= j < ny and not self.blocked[i, j]

    def segment_free(self, a, b) -> bool:
        return _visible(self.blocked, self.x0, self.y0, self.res, float(a[0]), float(a[1]), float(b[0]), float(b[1]))

    def path_length(self, start, goal) -> float:
        """Length of the shortest free path from start to goal (x, y), inf when none exists."""
        path = self.path(start, goal)
        return math.inf if path is None else polyline_length(path)

    def path(self, start, goal) -> np.ndarray | None:
        """The shortest free path from start to goal as its corners ``(K, 2)`` (start and goal
        included; A* on the grid, then line-of-sight shortcuts), None when none exists."""
        if not (self.is_free(*start) and self.is_free(*goal)):
            return None
        if self.segment_free(start, goal):
            return np.array([start[:2], goal[:2]], np.float64)
        pts = self._cell_path(start, goal, np.zeros((0, 0)))
        return None if pts is None else pts[_string_pull(self.blocked, self.x0, self.y0, self.res, pts)]

    def guide_path(self, start, goal, margin: float = GUIDE_MARGIN, weight: float = GUIDE_WEIGHT) -> np.ndarray | None:
        """A path for a robot to follow, as its corners ``(K, 2)``, None when none exists.

        :meth:`path`'s shortest path grazes every corner at exactly the inflation radius, so a
        follower a few cm off it clips a door frame. Here each cell costs ``1 + weight * max(0,
        1 - c / margin)`` to cross, ``c`` its clearance (the distance from its centre to the
        nearest blocked cell: room beyond the robot's radius), as a costmap's inflation layer
        does: the A* path keeps ``margin`` from obstacles where the detour is cheap and runs
        down the middle of a passage where it is not. Its line-of-sight shortcuts must keep
        the clearance of the stretch they replace (at most ``margin``)."""
        if not (self.is_free(*start) and self.is_free(*goal)):
            return None
        clear = self.clearance
        cost = 1.0 + weight * np.clip(1.0 - clear / margin, 0.0, 1.0)
        pts = self._cell_path(start, goal, cost)
        if pts is None:
            return None
        return pts[_string_pull_clear(self.blocked, clear, self.x0, self.y0, self.res, pts, margin)]

    @functools.cached_property
    def clearance(self) -> np.ndarray:
        """(NX, NY) each cell centre's distance (m) to the nearest blocked cell's, 0 on blocked
        ones; computed once per grid (a world without random boxes keeps one grid for all its
        episodes and re-plans)."""
        from scipy.ndimage import distance_transform_edt

        return distance_transform_edt(~self.blocked) * self.res

    def _cell_path(self, start, goal, cost: np.ndarray) -> np.ndarray | None:
        """A*'s path from start to goal as points ``(K, 2)``: start, the cells' centres, goal
        (``cost``: each cell's, or empty for 1 everywhere); None when unreachable."""
        si, sj = self.cell(*start)
        gi, gj = self.cell(*goal)
        cells = _astar(self.blocked, si, sj, gi, gj, _MOVES, cost)
        if len(cells) == 0:
            return None
        pts = np.empty((len(cells) + 2, 2))
        pts[0], pts[-1] = start[:2], goal[:2]
        pts[1:-1] = np.column_stack([self.x0 + (cells[:, 0] + 0.5) * self.res, self.y0 + (cells[:, 1] + 0.5) * self.res])
        return pts


@njit(cache=True)
def _add_prisms(blocked, x0, y0, res, boxes, cyls, inflate, max_z0):
    nx, ny = blocked.shape
    for kind in range(2):
        n = boxes.shape[0] if kind == 0 else cyls.shape[0]
        for i in range(n):
            if kind == 0:
                b = boxes[i]
                if b[5] >= max_z0:
                    continue
                cx, cy, rad = b[0], b[1], math.hypot(b[3], b[4]) + inflate
            else:
                c = cyls[i]
                if c[3] >= max_z0:
                    continue
                cx, cy, rad = c[0], c[1], c[2] + inflate
            i0, i1 = max(0, int((cx - rad - x0) / res)), min(nx, int((cx + rad - x0) / res) + 1)
            j0, j1 = max(0, int((cy - rad - y0) / res)), min(ny, int((cy + rad - y0) / res) + 1)
            for a in range(i0, i1):
                px = x0 + (a + 0.5) * res
                for b_ in range(j0, j1):
                    py = y0 + (b_ + 0.5) * res
                    if kind == 0:
                        cc, ss = math.cos(b[2]), math.sin(b[2])
                        dx, dy = px - b[0], py - b[1]
                        qx = abs(dx * cc + dy * ss) - b[3]
                        qy = abs(-dx * ss + dy * cc) - b[4]
                        d = math.hypot(max(qx, 0.0), max(qy, 0.0)) + min(max(qx, qy), 0.0)
                    else:
                        d = math.hypot(px - cx, py - cy) - c[2]
                    if d < inflate:
                        blocked[a, b_] = True


@njit(cache=True)
def _astar(blocked, si, sj, gi, gj, moves, cost):
    """A* over grid cells; returns the cell path (K, 2) from start to goal, empty if unreachable.
    ``cost`` (NX, NY) >= 1: a move costs its length times the mean of its two cells' costs
    (empty: 1 everywhere, the plain shortest path)."""
    uniform = cost.shape[0] == 0
    nx, ny = blocked.shape
    g = np.full((nx, ny), np.inf)
    parent = np.full((nx, ny), -1, np.int64)
    closed = np.zeros((nx, ny), np.bool_)
    g[si, sj] = 0.0
    heap = [(math.hypot(gi - si, gj - sj), si, sj)]
    while heap:
        f, i, j = heapq.heappop(heap)
        if closed[i, j]:
            continue
        if i == gi and j == gj:
            n = 1
            c = i * ny + j
            while c != si * ny + sj:
                c = parent[c // ny, c % ny]
                n += 1
            path = np.empty((n, 2), np.int64)
            c = i * ny + j
            for k in range(n - 1, -1, -1):
                path[k, 0], path[k, 1] = c // ny, c % ny
                if k > 0:
                    c = parent[c // ny, c % ny]
            return path
        closed[i, j] = True
        for m in range(moves.shape[0]):
            di, dj = moves[m, 0], moves[m, 1]
            ni, nj = i + di, j + dj
            if ni < 0 or nj < 0 or ni >= nx or nj >= ny or blocked[ni, nj] or closed[ni, nj]:
                continue
            if abs(di) == 2:  # knight move: both cells its segment crosses must be free
                if blocked[i + di // 2, j] or blocked[i + di // 2, j + dj]:
                    continue
            elif abs(dj) == 2:
                if blocked[i, j + dj // 2] or blocked[i + di, j + dj // 2]:
                    continue
            elif abs(di) + abs(dj) == 2:  # diagonal: no corner cutting
                if blocked[i + di, j] or blocked[i, j + dj]:
                    continue
            step = math.sqrt(di * di + dj * dj)
            ng = g[i, j] + (step if uniform else step * 0.5 * (cost[i, j] + cost[ni, nj]))
            if ng < g[ni, nj]:
                g[ni, nj] = ng
                parent[ni, nj] = i * ny + j
                heapq.heappush(heap, (ng + math.hypot(gi - ni, gj - nj), ni, nj))
    return np.empty((0, 2), np.int64)


@njit(cache=True)
def _visible(blocked, x0, y0, res, ax, ay, bx, by):
    """True when every sample (every res/4) of the segment a-b lies in a free cell."""
    nx, ny = blocked.shape
    n = max(2, int(math.hypot(bx - ax, by - ay) / (0.25 * res)) + 1)
    for k in range(n):
        s = k / (n - 1)
        i = int(math.floor((ax + s * (bx - ax) - x0) / res))
        j = int(math.floor((ay + s * (by - ay) - y0) / res))
        if i < 0 or j < 0 or i >= nx or j >= ny or blocked[i, j]:
            return False
    return True


@njit(cache=True)
def _string_pull(blocked, x0, y0, res, pts):
    """Indices of the path's corners after greedy line-of-sight shortcuts (any-angle smoothing)."""
    keep = [0]
    a = 0
    n = pts.shape[0]
    while a < n - 1:
        b = n - 1
        while b > a + 1 and not _visible(blocked, x0, y0, res, pts[a, 0], pts[a, 1], pts[b, 0], pts[b, 1]):
            b -= 1
        keep.append(b)
        a = b
    return np.array(keep, np.int64)


@njit(cache=True)
def _min_clearance(clear, x0, y0, res, ax, ay, bx, by):
    """The least clearance of the cells under the segment a-b (samples every res/4)."""
    nx, ny = clear.shape
    n = max(2, int(math.hypot(bx - ax, by - ay) / (0.25 * res)) + 1)
    low = math.inf
    for k in range(n):
        s = k / (n - 1)
        i = int(math.floor((ax + s * (bx - ax) - x0) / res))
        j = int(math.floor((ay + s * (by - ay) - y0) / res))
        if i < 0 or j < 0 or i >= nx or j >= ny:
            return 0.0
        low = min(low, clear[i, j])
    return low


@njit(cache=True)
def _string_pull_clear(blocked, clear, x0, y0, res, pts, margin):
    """:func:`_string_pull` whose shortcut from corner a to b must also keep, less half a cell,
    the least clearance of the points it replaces (at most ``margin``)."""
    keep = [0]
    a = 0
    n = pts.shape[0]
    nx, ny = clear.shape
    need = np.empty(n)
    while a < n - 1:
        low = margin
        for k in range(a, n):  # need[k]: the least clearance of points a..k, capped at margin
            i = min(max(int(math.floor((pts[k, 0] - x0) / res)), 0), nx - 1)
            j = min(max(int(math.floor((pts[k, 1] - y0) / res)), 0), ny - 1)
            low = min(low, clear[i, j])
            need[k] = low
        b = n - 1
        while b > a + 1 and not (_visible(blocked, x0, y0, res, pts[a, 0], pts[a, 1], pts[b, 0], pts[b, 1])
                                 and _min_clearance(clear, x0, y0, res, pts[a, 0], pts[a, 1], pts[b, 0], pts[b, 1])
                                 >= need[b] - 0.5 * res):
            b -= 1
        keep.append(b)
        a = b
    return np.array(keep, np.int64)
