"""Episode set-up: robot start, goal, random boxes and pedestrian positions, from a seeded RNG.

Order of draws (fixed, so a seed fixes the episode): start, goal, boxes, pedestrians. A start
or goal is valid when it lies in ``spawn.region``, not strictly inside a forbidden rectangle,
with ``spawn.clearance`` of free space around the footprint; the goal also has to be at a
straight-line distance in ``spawn.goal_distance`` and reachable on the inflated map with the
boxes in place. When no episode is feasible after ``spawn.max_tries`` tries,
:class:`~bevnav.errors.ScenarioError` says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bevnav.errors import ScenarioError
from bevnav.robot.paths import polyline_length
from bevnav.sim.geometry import clearance
from bevnav.sim.planner import GridMap
from bevnav.sim.scenario import Scenario


@dataclass
class Episode:
    start: np.ndarray  # (3,) x, y, yaw
    goal: np.ndarray  # (2,)
    boxes: np.ndarray  # (count, 7) this episode's random boxes
    optimal_path_length: float  # shortest free path start -> goal (m), boxes included
    pedestrians: np.ndarray  # (P, 2) start positions
    path: np.ndarray | None = None  # (K, 2) that path's corners, start and goal included


class Spawner:
    """Draws feasible episodes for one scenario and robot size."""

    def __init__(self, scenario: Scenario, robot_radius: float, robot_height: float, map_resolution: float = 0.1,
                 pedestrians: list[tuple[int, int]] | None = None, pedestrian_radius: float = 0.35):
        self.sc = scenario
        self.radius = robot_radius
        self.height = robot_height
        ext = scenario.extent
        # keep the grid under ~0.5 M cells for big worlds
        res = max(map_resolution, math.sqrt((ext[1] - ext[0]) * (ext[3] - ext[2]) / 5e5))
        self.map = GridMap.from_prisms(ext, res, scenario.boxes, scenario.cylinders, robot_radius, robot_height)
        self._boxes = scenario.boxes[None]
        self._cyls = scenario.cylinders[None]
        self.pedestrians = list(pedestrians or [])  # (group, member) pairs
        self.pedestrian_radius = pedestrian_radius
        sp = scenario.spawn
        if sp.starts is not None:
            d = self._static_clearance(sp.starts[:, :2])
            bad = np.flatnonzero(d < robot_radius)
            if bad.size:
                raise ScenarioError(scenario.file, f"spawn.starts[{bad[0]}]",
                                    f"start {sp.starts[bad[0]].tolist()} overlaps an obstacle for a robot of radius {robot_radius}")

    def _static_clearance(self, xy: np.ndarray) -> np.ndarray:
        return clearance(xy.reshape(1, -1, 2), self._boxes, np.array([len(self.sc.boxes)]), self._cyls,
                         np.array([len(self.sc.cylinders)]), self.height)[0]

    def _valid_point(self, x: float, y: float) -> bool:
        sp = self.sc.spawn
        x0, x1, y0, y1 = sp.region
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            return False
        for r in sp.forbidden:
            if r[0] < x < r[1] and r[2] < y < r[3]:
                return False
        return self._static_clearance(np.array([x, y]))[0] >= self.radius + sp.clearance

    def _uniform(self, rng, region):
        return rng.uniform(region[0], region[1]), rng.uniform(region[2], region[3])

    def _start(self, rng) -> np.ndarray:
        sp = self.sc.spawn
        yaw = rng.uniform(*sp.yaw_range)  # drawn even for a given yaw: the episode's other draws stay the same
        if sp.starts is not None:
            s = sp.starts[rng.integers(len(sp.starts))]
            return np.array([s[0], s[1], s[2] if sp.start_yaw == "given" else yaw])
        for _ in range(sp.max_tries):
            x, y = self._uniform(rng, sp.region)
            if self._valid_point(x, y):
                return np.array([x, y, yaw])
        raise ScenarioError(self.sc.file, "spawn", f"no valid start found in {sp.max_tries} tries "
                                                   f"(region {list(sp.region)}, clearance {sp.clearance})")

    def _goal(self, rng, start) -> np.ndarray | None:
        sp = self.sc.spawn
        if sp.goals is not None:
            return sp.goals[rng.integers(len(sp.goals))].copy()
        lo, hi = sp.goal_distance
        for _ in range(sp.max_tries):
            x, y = self._uniform(rng, sp.region)
            d = math.hypot(x - start[0], y - start[1])
            if lo <= d <= hi and self._valid_point(x, y):
                return np.array([x, y])
        return None

    def _random_boxes(self, rng, start, goal) -> np.ndarray | None:
        rb = self.sc.random_boxes
        if rb is None or rb.count == 0:
            return np.zeros((0, 7))
        out = np.zeros((rb.count, 7))
        for k in range(rb.count):
            for _ in range(self.sc.spawn.max_tries):
                x, y = self._uniform(rng, rb.region)
                yaw = rb.yaw if rb.yaw is not None else rng.uniform(-math.pi, math.pi)
                if any(r[0] < x < r[1] and r[2] < y < r[3] for r in self.sc.spawn.forbidden):
                    continue
                if math.hypot(x - start[0], y - start[1]) >= rb.min_dist_start and \
                        math.hypot(x - goal[0], y - goal[1]) >= rb.min_dist_goal:
                    out[k] = [x, y, yaw, rb.size[0] / 2, rb.size[1] / 2, 0.0, rb.size[2]]
                    break
            else:
                return None
        return out

    def _pedestrian_positions(self, rng, start, goal, boxes) -> np.ndarray:
        """PEDSIM cluster placement (uniform in each group's dx x dy rectangle), redrawn where a
        draw would overlap an obstacle or an earlier pedestrian, or come within 0.5 m of the
        robot's start or the goal; the rectangle grows by a quarter every 5 failed draws (a
        PEDSIM cluster of 8 in 1 x 1.5 m cannot hold 8 discs of 0.35 m)."""
        P, r = len(self.pedestrians), self.pedestrian_radius
        out = np.zeros((P, 2))
        bx = np.concatenate([self.sc.boxes, boxes]) if len(boxes) else self.sc.boxes
        nb, nc = np.array([len(bx)]), np.array([len(self.sc.cylinders)])
        for i, (g, _) in enumerate(self.pedestrians):
            grp = self.sc.pedestrian_groups[g]
            for k in range(60):
                size = np.array([grp.dx, grp.dy]) * (1.0 + 0.25 * (k // 5)) + 0.1 * (k // 5)
                p = np.array([grp.x, grp.y]) + rng.uniform(-0.5, 0.5, 2) * size
                free = clearance(p.reshape(1, 1, 2), bx[None], nb, self._cyls, nc, 1.7)[0, 0] >= r
                apart = i == 0 or np.min(np.hypot(*(out[:i] - p).T)) >= 2 * r
                clear_robot = math.hypot(*(p - start[:2])) >= self.radius + r + 0.5
                clear_goal = math.hypot(*(p - goal)) >= r + 0.5
                if free and apart and clear_robot and clear_goal:
                    break
            out[i] = p  # the last draw when none fit: the crowd model pushes agents apart
        return out

    def grid_with(self, boxes: np.ndarray) -> GridMap:
        """The world's inflated grid with an episode's random ``boxes`` (K, 7) rasterised in."""
        return self.map.with_prisms(boxes, np.zeros((0, 5)), self.radius, self.height) if len(boxes) else self.map

    def guide(self, boxes: np.ndarray, start, goal) -> tuple[np.ndarray | None, GridMap]:
        """A path for a robot to follow from ``start`` to ``goal`` (x, y) among the world and an
        episode's ``boxes`` (:meth:`~bevnav.sim.planner.GridMap.guide_path`: away from obstacles
        where there is room), and the grid it was planned on."""
        grid = self.grid_with(boxes)
        return grid.guide_path(start[:2], goal[:2]), grid

    def sample(self, rng: np.random.Generator, start=None, goal=None) -> Episode:
        """A feasible episode. ``start`` (x, y, yaw) and/or ``goal`` (x, y) fix those parts."""
        sp = self.sc.spawn
        fixed_start = None if start is None else np.asarray(start, np.float64).reshape(3)
        fixed_goal = None if goal is None else np.asarray(goal, np.float64).reshape(2)
        for _ in range(sp.max_tries):
            start = fixed_start if fixed_start is not None else self._start(rng)
            goal = fixed_goal if fixed_goal is not None else self._goal(rng, start)
            if goal is None:
                continue
            boxes = self._random_boxes(rng, start, goal)
            if boxes is None:
                continue
            path = self.grid_with(boxes).path(start[:2], goal)
            if path is None:
                continue
            peds = self._pedestrian_positions(rng, start, goal, boxes)
            return Episode(start=start, goal=goal, boxes=boxes, optimal_path_length=polyline_length(path),
                           pedestrians=peds, path=path)
        raise ScenarioError(self.sc.file, "spawn", f"no feasible start/goal/boxes found in {sp.max_tries} tries "
                                                   f"(goal_distance {list(sp.goal_distance)}, clearance {sp.clearance})")
