"""A batch of independent worlds of one scenario, stepped together.

``BatchedWorld`` owns every array of the simulation for E environments: robot poses, goals,
the prisms each env's sensor sees (static prisms + that env's random boxes; static cylinders +
that env's pedestrians) and the crowd. It knows nothing of rewards or learning: the Gymnasium
layer (:mod:`bevnav.envs`) turns its state into observations and rewards.
"""

from __future__ import annotations

import math

import numpy as np

from bevnav.robot.body import (COLLISION_MODELS, P3DX_FOOTPRINT, RobotConfig, goal_polar,  # noqa: F401 - re-exported
                               integrate_unicycle, robot_config, to_base, to_world)
from bevnav.robot.sensors import SensorConfig
from bevnav.sim.crowd import Crowd, SocialForceParams
from bevnav.sim.geometry import (PARALLEL_MIN_ENVS, box_sdf, capsules_from_prisms, clearance, footprint_clearance,
                                  points_on_cylinders)
from bevnav.sim.scenario import Scenario, load_scenario, pedestrian_routes, select_pedestrians
from bevnav.sim.sensors import Sensor
from bevnav.sim.spawn import Episode, Spawner


PEDESTRIAN_HEIGHT = 1.7  # the camera sees pedestrians as 1.7 m cylinders
class BatchedWorld:
    """E copies of a scenario with a robot, a sensor and (optionally) a crowd each."""

    def __init__(self, scenario: Scenario | str, num_envs: int = 1, pedestrians: int = 0,
                 sensor: str | SensorConfig = "d435", robot: RobotConfig = RobotConfig(), crowd_params=None):
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        self.num_envs = E = int(num_envs)
        self.robot = robot
        self.sensor = Sensor(sensor)
        picked = select_pedestrians(sc, pedestrians)
        self.num_pedestrians = P = len(picked)
        self.crowd = None
        if P:
            params = crowd_params or SocialForceParams()
            routes, lens = pedestrian_routes(sc, picked)
            # threads pay off for batches, as for the ray cast (geometry.PARALLEL_MIN_ENVS)
            self.crowd = Crowd(E, routes, lens, params, parallel=E >= PARALLEL_MIN_ENVS)
            self.pedestrian_radius = params.radius
            static_caps = capsules_from_prisms(sc.boxes, sc.cylinders, PEDESTRIAN_HEIGHT)
        else:
            self.pedestrian_radius = 0.35
            static_caps = np.zeros((0, 5))
        spawner = Spawner(sc, robot.radius, robot.height, pedestrians=picked, pedestrian_radius=self.pedestrian_radius)
        # per env: its world and what draws its episodes (one for all, until set_scenario gives an env its own)
        self.scenarios, self.spawners = [sc] * E, [spawner] * E

        n_rb = _random_box_count(sc)
        self.n_random = np.full(E, n_rb, np.int64)  # each env's random boxes an episode (its world's count)
        nbs, ncs = len(sc.boxes), len(sc.cylinders)
        self.num_static_boxes, self.num_static_cyls = nbs, ncs  # the first world's (pedestrians come after them)
        self.static_nb, self.static_nc = np.full(E, nbs, np.int64), np.full(E, ncs, np.int64)  # each env's
        self.boxes = np.zeros((E, nbs + n_rb, 7))
        self.boxes[:, :nbs] = sc.boxes
        self.nb = np.full(E, nbs + n_rb, np.int64)
        self.cyls = np.zeros((E, ncs + P, 5))
        self.cyls[:, :ncs] = sc.cylinders
        self.cyls[:, ncs:, 2] = self.pedestrian_radius
        self.cyls[:, ncs:, 4] = PEDESTRIAN_HEIGHT
        self.nc = np.full(E, ncs + P, np.int64)
        # crowd obstacles: static capsules + each env's random boxes as capsules
        self._caps = np.zeros((E, len(static_caps) + n_rb, 5))
        self._caps[:, : len(static_caps)] = static_caps
        self.n_static_caps = np.full(E, len(static_caps), np.int64)  # each env's (its world's walls and objects)
        self.n_caps = np.full(E, len(static_caps) + n_rb, np.int64)

        # the collision rectangle as the numba kernel takes it (None: the disc)
        self._footprint = None if robot.footprint is None else np.asarray(robot.footprint, np.float64)
        self.pose = np.zeros((E, 3))
        self.vel = np.zeros((E, 2))  # last commanded (v, w)
        self.goal = np.zeros((E, 2))
        self.optimal_path_length = np.zeros(E)
        self.paths: list[np.ndarray | None] = [None] * E  # each env's planned path (Episode.path, or guide's)
        self.path_grids: list = [None] * E  # the grid each guide path was planned on (None: Episode.path's)

    # ----------------------------------------------------------------------------------
    def reset_env(self, e: int, rng: np.random.Generator, start=None, goal=None) -> Episode:
        """Draw a new episode for env ``e`` from ``rng`` (``start``/``goal`` fix those parts)."""
        ep = self.spawners[e].sample(rng, start, goal)
        self.pose[e] = ep.start
        self.vel[e] = 0.0
        self.goal[e] = ep.goal
        self.optimal_path_length[e] = ep.optimal_path_length
        self.paths[e], self.path_grids[e] = ep.path, None
        nbs = self.static_nb[e]
        self.boxes[e, nbs:nbs + self.n_random[e]] = ep.boxes
        if self.crowd is not None:
            n = self.n_static_caps[e]
            self._caps[e, n:n + self.n_random[e]] = capsules_from_prisms(ep.boxes, np.zeros((0, 5)),
                                                                         PEDESTRIAN_HEIGHT)
            self.crowd.reset(np.array([e]), ep.pedestrians[None])
            self._sync_pedestrians()
        return ep

    def guide(self, e: int) -> np.ndarray | None:
        """Plan a path ``(K, 2)`` for env ``e``'s robot to follow from where it is to its goal,
        around the world's obstacles and the episode's boxes with a margin where there is room
        (:meth:`~bevnav.sim.spawn.Spawner.guide`): kept in :attr:`paths`, its grid in
        :attr:`path_grids`. None (both kept as they were) where the robot stands in no room."""
        path, grid = self.spawners[e].guide(self.random_boxes(e), self.pose[e, :2], self.goal[e])
        if path is not None:
            self.paths[e], self.path_grids[e] = path, grid
        return path

    @property
    def scenario(self) -> Scenario:
        """Env 0's world (every env's, unless :meth:`set_scenario` gave one its own)."""
        return self.scenarios[0]

    def set_scenario(self, e: int, sc: Scenario) -> None:
        """Give env ``e`` another world (its next :meth:`reset_env` draws an episode in it): its
        static prisms and its count of random boxes replace the old world's, the arrays grow
        where it has more. The world must have room for the batch's pedestrians (their number
        and slots are shared by the batch; their routes become the world's)."""
        n_rb, P = _random_box_count(sc), self.num_pedestrians
        picked = select_pedestrians(sc, P)  # a world with fewer than P is a ScenarioError
        nbs, ncs = len(sc.boxes), len(sc.cylinders)
        self.boxes, self.cyls = _with_rows(self.boxes, nbs + n_rb), _with_rows(self.cyls, ncs + P)
        self.boxes[e], self.cyls[e] = 0.0, 0.0
        self.boxes[e, :nbs], self.cyls[e, :ncs] = sc.boxes, sc.cylinders
        self.static_nb[e], self.static_nc[e] = nbs, ncs
        self.n_random[e] = n_rb
        self.nb[e], self.nc[e] = nbs + n_rb, ncs + P
        if P:
            self.cyls[e, ncs:, 2], self.cyls[e, ncs:, 4] = self.pedestrian_radius, PEDESTRIAN_HEIGHT
            self.crowd.set_routes(e, *pedestrian_routes(sc, picked))
            caps = capsules_from_prisms(sc.boxes, sc.cylinders, PEDESTRIAN_HEIGHT)
            self._caps = _with_rows(self._caps, len(caps) + n_rb)
            self._caps[e] = 0.0
            self._caps[e, :len(caps)] = caps
            self.n_static_caps[e], self.n_caps[e] = len(caps), len(caps) + n_rb
        self.scenarios[e] = sc
        self.spawners[e] = Spawner(sc, self.robot.radius, self.robot.height, pedestrians=picked,
                                   pedestrian_radius=self.pedestrian_radius)

    def pedestrian_slots(self) -> np.ndarray:
        """(E, P) the columns of :attr:`cyls` that hold each env's pedestrians (after its world's
        static cylinders)."""
        return self.static_nc[:, None] + np.arange(self.num_pedestrians)[None, :]

    def pedestrian_cylinders(self) -> np.ndarray:
        """(E, P, 5) each env's pedestrians as the cylinders the sensor and collisions see."""
        return self.cyls[np.arange(self.num_envs)[:, None], self.pedestrian_slots()]

    def random_boxes(self, e: int) -> np.ndarray:
        """(n, 7) env ``e``'s random boxes of the current episode."""
        nbs = self.static_nb[e]
        return self.boxes[e, nbs:nbs + self.n_random[e]]

    @property
    def num_random_boxes(self) -> int:
        """The most random boxes any env's world places an episode."""
        return int(self.n_random.max())

    def _sync_pedestrians(self) -> None:
        self.cyls[np.arange(self.num_envs)[:, None], self.pedestrian_slots(), 0:2] = self.crowd.pos

    def step(self, v: np.ndarray, w: np.ndarray, active: np.ndarray | None = None) -> None:
        """Move every active env's robot with (v, w) for one control period, then the crowd."""
        new = integrate_unicycle(self.pose, v, w, self.robot.dt)
        if active is None:
            self.pose[:] = new
            self.vel[:, 0], self.vel[:, 1] = v, w
        else:
            self.pose[active] = new[active]
            self.vel[active, 0], self.vel[active, 1] = v[active], w[active]
        if self.crowd is not None:
            c = self.crowd
            frozen = None if active is None or active.all() else ~active
            if frozen is not None:  # envs reset this step keep their crowd where the reset put it
                keep = (c.pos[frozen].copy(), c.vel[frozen].copy(), c.wp[frozen].copy(), c._heading[frozen].copy())
            rv = np.stack([self.vel[:, 0] * np.cos(self.pose[:, 2]), self.vel[:, 0] * np.sin(self.pose[:, 2])], 1)
            c.step(self.robot.dt, self._caps, self.n_caps, self.pose[:, :2].copy(), rv, self.robot.radius)
            if frozen is not None:
                c.pos[frozen], c.vel[frozen], c.wp[frozen], c._heading[frozen] = keep
            self._sync_pedestrians()

    # ----------------------------------------------------------------------------------
    def clearances(self) -> tuple[np.ndarray, np.ndarray]:
        """(E,) free distance from the footprint to the nearest obstacle (pedestrians included),
        and (E,) to the nearest pedestrian (inf without pedestrians). Negative = overlap."""
        fp = self._footprint
        if fp is not None:  # the rectangle: pedestrians are among the cylinders, after the static ones
            d = footprint_clearance(self.pose, fp, self.boxes, self.nb, self.cyls, self.nc, self.robot.height)
            if not self.num_pedestrians:
                return d, np.full(self.num_envs, np.inf)
            dp = footprint_clearance(self.pose, fp, self.boxes[:, :0], np.zeros(self.num_envs, np.int64),
                                     self.pedestrian_cylinders(), np.full(self.num_envs, self.num_pedestrians),
                                     self.robot.height)
            return d, dp
        pts = self.pose[:, None, :2].copy()
        d = clearance(pts, self.boxes, self.nb, self.cyls, self.nc, self.robot.height)[:, 0] - self.robot.radius
        if self.num_pedestrians:
            dp = np.linalg.norm(self.crowd.pos - self.pose[:, None, :2], axis=2).min(1)
            dp = dp - self.pedestrian_radius - self.robot.radius
        else:
            dp = np.full(self.num_envs, np.inf)
        return d, dp

    def nearest_obstacle(self, e: int) -> tuple[str, float]:
        """The obstacle nearest to env ``e``'s robot (signed distances: the deepest overlap
        wins) as ``(kind, bearing)``: ``kind`` is ``"static"`` (the scenario's walls and objects),
        ``"box"`` (one of the episode's random boxes) or ``"pedestrian"``; ``bearing`` (degrees,
        counter-clockwise from the heading) points from base_link at its nearest point. "Nearest"
        is measured as collisions are: from the disc's centre, or from the rectangle with a
        ``footprint`` (so at a collision it names what the body touched, not what is nearest to
        base_link). At a collision: what was hit and where; compare the bearing with the
        sensor's field of view (``self.sensor.cfg.hfov``)."""
        x, y, yaw = self.pose[e]
        fp = self._footprint
        no_boxes, no_cyls = self.boxes[e, :0], self.cyls[e, :0]

        def body(boxes, cyls) -> float:
            return self._body_clearance(e, boxes, cyls)

        best, kind, point = np.inf, "static", (x, y)
        for i, (cx, cy, byaw, hx, hy, z0, _) in enumerate(self.boxes[e, :self.nb[e]]):
            if z0 >= self.robot.height:
                continue
            d = box_sdf(x, y, cx, cy, byaw, hx, hy) if fp is None else body(self.boxes[e, i:i + 1], no_cyls)
            if d < best:
                c, s = math.cos(byaw), math.sin(byaw)
                lx = np.clip((x - cx) * c + (y - cy) * s, -hx, hx)  # nearest point, in the box frame
                ly = np.clip(-(x - cx) * s + (y - cy) * c, -hy, hy)
                best, kind, point = d, "static" if i < self.static_nb[e] else "box", (cx + lx * c - ly * s,
                                                                                         cy + lx * s + ly * c)
        for i, (cx, cy, r, z0, _) in enumerate(self.cyls[e, :self.nc[e]]):
            if z0 >= self.robot.height:
                continue
            dc = math.hypot(cx - x, cy - y)
            d = dc - r if fp is None else body(no_boxes, self.cyls[e, i:i + 1])
            if d < best:
                k = r / max(dc, 1e-9)
                best, kind, point = d, "static" if i < self.static_nc[e] else "pedestrian", (cx + (x - cx) * k,
                                                                                             cy + (y - cy) * k)
        rel = math.atan2(point[1] - y, point[0] - x) - yaw
        return kind, math.degrees((rel + math.pi) % (2 * math.pi) - math.pi)

    def nearest_obstacle_kind(self, e: int) -> str:
        """:meth:`nearest_obstacle`'s kind."""
        return self.nearest_obstacle(e)[0]

    def contact_bearing(self, e: int) -> float:
        """:meth:`nearest_obstacle`'s bearing (degrees from the heading)."""
        return self.nearest_obstacle(e)[1]

    def nearest_pedestrian(self, e: int) -> int:
        """Index (0..num_pedestrians-1) of the pedestrian nearest to env ``e``'s robot, measured
        as collisions are (disc centre or footprint); -1 without pedestrians. At a pedestrian
        collision: the one that was hit."""
        P = self.num_pedestrians
        if P == 0:
            return -1
        x, y = self.pose[e, :2]
        peds = self.cyls[e, self.static_nc[e]:self.static_nc[e] + P]
        if self._footprint is None:
            return int(np.argmin(np.hypot(peds[:, 0] - x, peds[:, 1] - y) - peds[:, 2]))
        return int(np.argmin([self._body_clearance(e, self.boxes[e, :0], peds[i:i + 1]) for i in range(P)]))

    def _body_clearance(self, e: int, boxes: np.ndarray, cyls: np.ndarray) -> float:
        """Env ``e``'s footprint's clearance to these prisms alone (``boxes (B, 7)``, ``cyls (C, 5)``)."""
        return float(footprint_clearance(self.pose[e:e + 1], self._footprint, np.ascontiguousarray(boxes[None]),
                                         np.array([len(boxes)]), np.ascontiguousarray(cyls[None]),
                                         np.array([len(cyls)]), self.robot.height)[0])

    def pedestrians_in_cloud(self, points: np.ndarray, min_points: int = 3, margin: float = 0.1) -> np.ndarray:
        """(E, P) bool: which pedestrians the clouds ``points`` (E, N, 3), base_link, as
        :meth:`observe` returned them for the current poses) show: at least ``min_points`` points
        within ``margin`` of a pedestrian's cylinder (side and height). What the policy could
        have seen of each, not a line-of-sight test: occluded or out-of-view pedestrians have no
        points, nor do those the cloud's random downsampling missed."""
        if self.num_pedestrians == 0:
            return np.zeros((self.num_envs, 0), bool)
        # floor_z: an empty cloud is all zeros (no return at all), never a point on anything
        peds = np.ascontiguousarray(self.pedestrian_cylinders())
        return points_on_cylinders(self.pose, np.asarray(points, np.float32), peds, margin,
                                   self.sensor.cfg.floor_z) >= min_points

    def rectangle_clearance(self, e: int, footprint=P3DX_FOOTPRINT) -> float:
        """Env ``e``'s clearance measured with a rectangular ``footprint`` (the P3-DX's by default)
        whatever the collision model: at a disc collision, whether the body itself touched
        (negative) or how far it was."""
        return float(footprint_clearance(self.pose[e:e + 1], np.asarray(footprint, np.float64), self.boxes[e:e + 1],
                                         self.nb[e:e + 1], self.cyls[e:e + 1], self.nc[e:e + 1], self.robot.height)[0])

    def goal_polar(self) -> np.ndarray:
        """(E, 2) goal distance (m) and heading error (rad, [-pi, pi]) in the robot frame."""
        return goal_polar(self.pose, self.goal)

    def observe(self, seeds: np.ndarray, depth_image: bool = False, ids: np.ndarray | None = None):
        """Point clouds (E, N, 3) float32 in base_link (and depth images) for every env, or for ``ids``."""
        if ids is None:
            return self.sensor.observe(self.pose, self.boxes, self.nb, self.cyls, self.nc, seeds, depth_image)
        return self.sensor.observe(self.pose[ids], self.boxes[ids], self.nb[ids], self.cyls[ids], self.nc[ids],
                                   seeds, depth_image)


def _random_box_count(sc: Scenario) -> int:
    """How many random boxes each episode of ``sc`` places."""
    return sc.random_boxes.count if sc.random_boxes else 0


def _with_rows(a: np.ndarray, rows: int) -> np.ndarray:
    """``a`` (E, R, D), zero-padded to at least ``rows`` rows (the prisms beyond a count are ignored)."""
    if a.shape[1] >= rows:
        return a
    out = np.zeros((a.shape[0], rows, a.shape[2]))
    out[:, :a.shape[1]] = a
    return out
