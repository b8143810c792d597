"""Pedestrians: the social force model of PEDSIM (libpedsim), batched over envs and agents.

Every env holds ``P`` pedestrians, each at its own state, on the same routes unless
:meth:`Crowd.set_routes` gives an env its own (another world's). One call
to :meth:`Crowd.step` advances all envs by ``duration`` seconds in substeps of about
``params.dt`` (PEDSIM runs at 25 Hz). Per substep, as ``Ped::Tscene::moveAgents`` does:

1. update states: an agent within ``r`` of its current waypoint centre targets the next
   one (routes loop, as PEDSIM's area waypoints in a cycling waypoint list);
2. compute every agent's forces from the same snapshot of positions and velocities;
3. move: ``v += h a``, cap ``|v| <= vmax``, ``p += h v`` (semi-implicit Euler).

The forces follow libpedsim's ``Ped::Tagent`` (pedsim_ros, ``3rdparty/libpedsim/src/
ped_agent.cpp``, ``ped_waypoint.cpp``, ``ped_obstacle.cpp``; srl-freiburg/pedsim_ros and the
TempleRAIL/pedsim_ros_with_gazebo fork that DRL-VO's lobby uses), with the parameters of
``shared/reference/official_code.md`` (libpedsim's constructor defaults are social 2.1 and
sigma 0.8; pedsim_simulator's ``Config`` overrides them with about 5 and 0.2)::

    a = f_des * F_desired + f_soc * F_social + f_obs * F_obstacle

    F_desired  = (v0 e_i - v_i) / tau                   e_i: unit vector to the waypoint
    F_social   = sum_j  -exp(-d/B - (n' B theta)^2) t_ij
                        -sign(theta) exp(-d/B - (n B theta)^2) left(t_ij)
                 D_ij = lambda (v_i - v_j) + e_ij,  t_ij = D_ij / |D_ij|,  B = gamma |D_ij|
                 e_ij: unit vector from i to j, d = |p_j - p_i|, theta = angle from t_ij to e_ij
                 (Moussaid et al. 2009; neighbours within 10 m)
    F_obstacle = exp(-(d_o - r) / sigma) n_o             closest obstacle only;
                 d_o: distance to its surface, n_o: unit vector from it to the agent

libpedsim uses one number, ``vmax``, both as the desired speed ``v0`` and as the speed cap
(``Tagent::move``), so the cap defaults to the desired speed (``max_speed_factor = 1``);
PySocialForce's 1.3 x is an option. libpedsim's obstacles are line segments; ours are
capsules (a segment with a radius), so ``d_o`` is the segment distance minus the radius.
The robot is an agent in the social force (PEDSIM adds it to the scene as a ``ROBOT``
agent); a robot bigger than a pedestrian is felt at its surface: ``d`` is reduced by
``robot_radius - radius``, then divided by ``robot_diff_scale`` (PEDSIM's
``robotPosDiffScalingFactor``: 5 upstream, 2 in DRL-VO's fork; 1 here by default).

Deterministic (no randomness inside :meth:`Crowd.step`) and NaN-free: coincident agents
repel along a fixed axis, an agent on a waypoint centre or on an obstacle's axis gets a
well-defined direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from bevnav.jit import njit, prange

__all__ = ["SocialForceParams", "Crowd", "spawn_positions"]


@dataclass(frozen=True)
class SocialForceParams:
    """Social force model parameters; defaults are PEDSIM's (libpedsim ``Ped::Tagent``) and the paper's."""

    dt: float = 1.0 / 25.0  # internal substep (s): PEDSIM updates at 25 Hz
    desired_speed: float = 1.0  # v0 (m/s): the paper sets pedestrians to 1 m/s
    max_speed_factor: float = 1.0  # vmax = factor * v0; libpedsim: vmax is v0 itself
    radius: float = 0.35  # agent radius r (m), used against obstacles and the robot
    relaxation_time: float = 0.5  # tau (s)
    force_desired: float = 1.0  # f_des
    force_social: float = 5.1  # f_soc
    lambda_importance: float = 2.0  # lambda: velocity vs position in D_ij
    gamma: float = 0.35  # B = gamma |D_ij|
    n: float = 2.0  # angular interaction of the sideways force
    n_prime: float = 3.0  # angular interaction of the velocity force
    neighbor_range: float = 10.0  # libpedsim's neighbourhoodRange (m)
    force_obstacle: float = 10.0  # f_obs
    sigma_obstacle: float = 0.2  # sigma (m)
    avoid_robot: bool = True  # the robot enters the social force as an agent
    robot_diff_scale: float = 1.0  # PEDSIM's robotPosDiffScalingFactor (d / scale for the robot): 5 upstream, 2 in DRL-VO's fork
    heading_min_speed: float = 0.05  # below this speed (m/s) the heading is kept

    def __post_init__(self):
        for name in ("dt", "relaxation_time", "gamma", "robot_diff_scale", "sigma_obstacle", "max_speed_factor"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SocialForceParams.{name} must be positive, got {getattr(self, name)!r}")
        for name in ("desired_speed", "radius", "neighbor_range", "heading_min_speed"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"SocialForceParams.{name} must not be negative, got {getattr(self, name)!r}")


# --------------------------------------------------------------------------------------
# Kernels. One env is advanced by _step_env; _step_envs loops over envs (serial or prange).
# --------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _social_force(pix, piy, vix, viy, pjx, pjy, vjx, vjy, d_offset, d_scale, tie, lam, gamma, n, n_prime):
    """Moussaid et al. (2009) force on agent i from agent j, as libpedsim's Tagent::socialForce."""
    dx = pjx - pix
    dy = pjy - piy
    dist = math.sqrt(dx * dx + dy * dy)
    if dist > 1e-9:
        ex = dx / dist  # e_ij: unit vector from i to j
        ey = dy / dist
    else:  # coincident: repel along a fixed axis (tie = +-1 by index order), not NaN
        ex = tie
        ey = 0.0
    d = max(dist - d_offset, 0.0) / d_scale
    # D_ij = lambda (v_i - v_j) + e_ij ; t_ij = D_ij / |D_ij|
    Dx = lam * (vix - vjx) + ex
    Dy = lam * (viy - vjy) + ey
    Dlen = math.sqrt(Dx * Dx + Dy * Dy)
    if Dlen < 1e-12:
        return 0.0, 0.0
    tx = Dx / Dlen
    ty = Dy / Dlen
    # theta: signed angle from t_ij to e_ij in (-pi, pi]
    theta = math.atan2(tx * ey - ty * ex, tx * ex + ty * ey)
    B = gamma * Dlen  # B = gamma ||D||
    f_vel = -math.exp(-d / B - (n_prime * B * theta) ** 2)
    sgn = 1.0 if theta > 0.0 else (-1.0 if theta < 0.0 else 0.0)
    f_ang = -sgn * math.exp(-d / B - (n * B * theta) ** 2)
    # f = f_vel t_ij + f_ang left(t_ij), left(t) = (-t_y, t_x)
    return f_vel * tx - f_ang * ty, f_vel * ty + f_ang * tx


@njit(cache=True)
def _step_env(pos, vel, wp, heading, routes, route_len, obstacles, n_obs, robot_pos, robot_vel,
              robot_radius, use_robot, n_sub, h, v0, vmax, radius, tau, f_des, f_soc, lam, gamma,
              n, n_prime, neighbor_range, f_obs, sigma, robot_scale, heading_min_speed):
    """Advance one env (pos, vel (P, 2), wp, heading (P,)) by n_sub substeps of h seconds."""
    P = pos.shape[0]
    acc = np.zeros((P, 2))
    range2 = neighbor_range * neighbor_range
    robot_offset = robot_radius - radius  # robot felt at its surface
    rx = robot_pos[0]  # the robot is held at robot_pos over the interval (it moves on env steps)
    ry = robot_pos[1]
    for _ in range(n_sub):
        # 1. update states: area waypoint reached -> next one, looping
        for i in range(P):
            L = route_len[i]
            if L > 0:
                w = wp[i]
                dx = routes[i, w, 0] - pos[i, 0]
                dy = routes[i, w, 1] - pos[i, 1]
                if dx * dx + dy * dy <= routes[i, w, 2] * routes[i, w, 2]:
                    wp[i] = (w + 1) % L
        # 2. forces from one snapshot
        for i in range(P):
            px = pos[i, 0]
            py = pos[i, 1]
            vx = vel[i, 0]
            vy = vel[i, 1]
            # F_desired = (v0 e_i - v_i) / tau ; e_i = 0 inside the waypoint area or without a route
            ex = 0.0
            ey = 0.0
            if route_len[i] > 0:
                w = wp[i]
                dx = routes[i, w, 0] - px
                dy = routes[i, w, 1] - py
                dist = math.sqrt(dx * dx + dy * dy)
                if dist > routes[i, w, 2] and dist > 1e-9:
                    ex = dx / dist
                    ey = dy / dist
            ax = f_des * (v0 * ex - vx) / tau
            ay = f_des * (v0 * ey - vy) / tau
            # F_social: sum over the other agents within the neighbourhood (and the robot)
            if f_soc > 0.0:
                sx = 0.0
                sy = 0.0
                for j in range(P):
                    if j == i:
                        continue
                    dx = pos[j, 0] - px
                    dy = pos[j, 1] - py
                    if dx * dx + dy * dy > range2:
                        continue
                    fx, fy = _social_force(px, py, vx, vy, pos[j, 0], pos[j, 1], vel[j, 0], vel[j, 1],
                                           0.0, 1.0, 1.0 if i < j else -1.0, lam, gamma, n, n_prime)
                    sx += fx
                    sy += fy
                if use_robot:
                    dx = rx - px
                    dy = ry - py
                    if dx * dx + dy * dy <= range2:
                        fx, fy = _social_force(px, py, vx, vy, rx, ry, robot_vel[0], robot_vel[1],
                                               robot_offset, robot_scale, 1.0, lam, gamma, n, n_prime)
                        sx += fx
                        sy += fy
                ax += f_soc * sx
                ay += f_soc * sy
            # F_obstacle = exp(-(d_o - r) / sigma) n_o, closest capsule only
            if f_obs > 0.0 and n_obs > 0:
                best = np.inf
                bnx = 0.0
                bny = 0.0
                for s in range(n_obs):
                    x1 = obstacles[s, 0]
                    y1 = obstacles[s, 1]
                    sdx = obstacles[s, 2] - x1
                    sdy = obstacles[s, 3] - y1
                    len2 = sdx * sdx + sdy * sdy
                    t = 0.0
                    if len2 > 0.0:
                        t = ((px - x1) * sdx + (py - y1) * sdy) / len2
                        t = min(max(t, 0.0), 1.0)
                    dx = px - (x1 + t * sdx)  # from the closest point to the agent
                    dy = py - (y1 + t * sdy)
                    dc = math.sqrt(dx * dx + dy * dy)
                    surf = dc - obstacles[s, 4]
                    if surf < best:
                        best = surf
                        if dc > 1e-9:
                            bnx = dx / dc
                            bny = dy / dc
                        elif len2 > 0.0:  # on the axis: push along the segment's left normal
                            sl = math.sqrt(len2)
                            bnx = -sdy / sl
                            bny = sdx / sl
                        else:
                            bnx = 1.0
                            bny = 0.0
                amount = math.exp(-(best - radius) / sigma)
                ax += f_obs * amount * bnx
                ay += f_obs * amount * bny
            acc[i, 0] = ax
            acc[i, 1] = ay
        # 3. move: v += h a ; |v| <= vmax ; p += h v
        for i in range(P):
            vx = vel[i, 0] + h * acc[i, 0]
            vy = vel[i, 1] + h * acc[i, 1]
            speed = math.sqrt(vx * vx + vy * vy)
            if speed > vmax:
                vx *= vmax / speed
                vy *= vmax / speed
            vel[i, 0] = vx
            vel[i, 1] = vy
            pos[i, 0] += h * vx
            pos[i, 1] += h * vy
            if speed > heading_min_speed:
                heading[i] = math.atan2(vy, vx)


def _step_envs(pos, vel, wp, heading, routes, route_len, obstacles, n_obs, robot_pos, robot_vel,
               robot_radius, use_robot, n_sub, h, v0, vmax, radius, tau, f_des, f_soc, lam, gamma,
               n, n_prime, neighbor_range, f_obs, sigma, robot_scale, heading_min_speed):
    for e in prange(pos.shape[0]):
        _step_env(pos[e], vel[e], wp[e], heading[e], routes[e], route_len[e], obstacles[e], n_obs[e], robot_pos[e],
                  robot_vel[e], robot_radius, use_robot, n_sub, h, v0, vmax, radius, tau, f_des, f_soc, lam,
                  gamma, n, n_prime, neighbor_range, f_obs, sigma, robot_scale, heading_min_speed)


# One kernel compiled twice (prange runs serially in the serial compilation).
_step_envs_serial = njit(cache=True)(_step_envs)
_step_envs_parallel = njit(cache=True, parallel=True)(_step_envs)


# Serial by default. Measured on the 2-core dev machine (lobby, P=20, 79 walls, E=16): the
# serial kernel takes about 0.8-1.4 ms per 0.1 s; the prange kernel 0.8 ms on idle cores but up
# to 8-12 ms when another process holds a core. `Crowd(..., parallel=True)` opts in;
# BatchedWorld does so for batches of >= 4 envs, like the ray cast (set NUMBA_NUM_THREADS=1
# on a shared machine).


class Crowd:
    """``P`` social-force pedestrians in each of ``num_envs`` envs, walking looping waypoint routes.

    State (read freely, write through :meth:`reset`): ``pos`` and ``vel`` ``(E, P, 2)``
    float64 in the world frame, ``wp`` ``(E, P)`` int64 index of each agent's current
    waypoint in its route, :attr:`heading` ``(E, P)`` yaw.
    """

    def __init__(self, num_envs: int, routes: np.ndarray, route_len: np.ndarray,
                 params: SocialForceParams = SocialForceParams(), parallel: bool = False):
        """routes: (P, W, 3) float waypoints (x, y, r) per pedestrian, padded; route_len: (P,) int.
        Every env starts with these routes (:meth:`set_routes` gives an env others). All agents
        start at the origin; call :meth:`reset`.
        parallel: step the envs with numba's prange kernel (off by default: see the note above)."""
        routes = np.ascontiguousarray(routes, dtype=np.float64)
        if routes.ndim == 2 and routes.shape[0] == 0:
            routes = routes.reshape(0, 1, 3)
        if routes.ndim != 3 or routes.shape[2] != 3:
            raise ValueError(f"routes must be (P, W, 3) waypoints x, y, r, got shape {routes.shape}")
        route_len = np.ascontiguousarray(route_len, dtype=np.int64).reshape(-1)
        P, W = routes.shape[:2]
        if route_len.shape != (P,):
            raise ValueError(f"route_len must be ({P},), got shape {route_len.shape}")
        if np.any(route_len < 0) or np.any(route_len > W):
            raise ValueError(f"route_len must be in 0..{W} (the routes' padded length), got {route_len.tolist()}")
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.num_envs = int(num_envs)
        self.num_pedestrians = P
        #: (E, P, W, 3) and (E, P): each env's routes (the same in all until :meth:`set_routes`)
        self.routes = np.ascontiguousarray(np.broadcast_to(routes, (num_envs, P, W, 3)))
        self.route_len = np.ascontiguousarray(np.broadcast_to(route_len, (num_envs, P)))
        self.params = params
        self.parallel = bool(parallel)
        self.pos = np.zeros((num_envs, P, 2))
        self.vel = np.zeros((num_envs, P, 2))
        self.wp = np.zeros((num_envs, P), dtype=np.int64)
        self._heading = np.zeros((num_envs, P))
        self._no_obstacles = np.zeros((num_envs, 0, 5))
        self._zeros_e2 = np.zeros((num_envs, 2))

    @property
    def heading(self) -> np.ndarray:
        """(E, P) yaw of each pedestrian's velocity; the last one is kept while nearly at rest."""
        return self._heading

    def reset(self, env_ids: np.ndarray, pos: np.ndarray, wp: np.ndarray | None = None) -> None:
        """Place the agents of envs ``env_ids`` at ``pos`` (k, P, 2), at rest, targeting ``wp`` (k, P) (default 0).

        Their heading faces their current waypoint."""
        env_ids = np.asarray(env_ids, dtype=np.int64).reshape(-1)
        k, P = env_ids.shape[0], self.num_pedestrians
        pos = np.asarray(pos, dtype=np.float64)
        if pos.shape != (k, P, 2):
            raise ValueError(f"pos must be ({k}, {P}, 2) for {k} env ids, got shape {pos.shape}")
        if not np.all(np.isfinite(pos)):
            raise ValueError("pos must be finite")
        if wp is None:
            wp = np.zeros((k, P), dtype=np.int64)
        wp = np.asarray(wp, dtype=np.int64)
        if wp.shape != (k, P):
            raise ValueError(f"wp must be ({k}, {P}), got shape {wp.shape}")
        lens = self.route_len[env_ids]  # (k, P)
        if np.any(wp < 0) or np.any(wp >= np.maximum(lens, 1)):
            raise ValueError("wp must index into each pedestrian's route (0 <= wp < route_len)")
        self.pos[env_ids] = pos
        self.vel[env_ids] = 0.0
        self.wp[env_ids] = wp
        target = self.routes[env_ids[:, None], np.arange(P)[None, :], wp, :2]  # (k, P, 2)
        d = target - pos
        self._heading[env_ids] = np.where(lens > 0, np.arctan2(d[..., 1], d[..., 0]), 0.0)

    def set_routes(self, e: int, routes: np.ndarray, route_len: np.ndarray) -> None:
        """Give env ``e`` other routes, (P, W', 3) and (P,), for the same number of pedestrians
        (another world's: :meth:`bevnav.sim.world.BatchedWorld.set_scenario`); the padded width
        grows to the longest route. Call :meth:`reset` for the env before its next step."""
        routes = np.asarray(routes, dtype=np.float64)
        route_len = np.asarray(route_len, dtype=np.int64).reshape(-1)
        P = self.num_pedestrians
        if routes.ndim != 3 or routes.shape[0] != P or routes.shape[2] != 3 or route_len.shape != (P,):
            raise ValueError(f"set_routes: env {e} has {P} pedestrians, got routes {routes.shape} and lengths "
                             f"{route_len.shape}")
        if routes.shape[1] > self.routes.shape[2]:  # wider routes: pad every env's
            self.routes = np.pad(self.routes, ((0, 0), (0, 0), (0, routes.shape[1] - self.routes.shape[2]), (0, 0)))
        self.routes[e] = 0.0
        self.routes[e, :, :routes.shape[1]] = routes
        self.route_len[e] = route_len

    def step(self, duration: float, obstacles: np.ndarray | None = None, n_obstacles: np.ndarray | None = None,
             robot_pos: np.ndarray | None = None, robot_vel: np.ndarray | None = None,
             robot_radius: float = 0.0) -> None:
        """Advance every env by ``duration`` seconds in ``ceil(duration / dt)`` equal substeps.

        obstacles: (E, S, 5) capsules x1, y1, x2, y2, radius (padded; (S, 5) is shared by all
        envs; None: none); n_obstacles: (E,) valid rows per env (default S).
        robot_pos, robot_vel: (E, 2) world frame; the robot is a disc of robot_radius, held at
        robot_pos over the interval, with velocity robot_vel (for the social force's velocity
        difference), that pedestrians avoid when ``params.avoid_robot`` (None: no robot).
        """
        if duration <= 0:
            return
        E, p = self.num_envs, self.params
        n_sub = max(1, math.ceil(duration / p.dt - 1e-9))
        h = duration / n_sub
        if obstacles is None:
            obstacles = self._no_obstacles
        obstacles = np.asarray(obstacles, dtype=np.float64)
        if obstacles.ndim == 2:
            obstacles = np.broadcast_to(obstacles, (E,) + obstacles.shape)
        if obstacles.ndim != 3 or obstacles.shape[0] != E or obstacles.shape[2] != 5:
            raise ValueError(f"obstacles must be ({E}, S, 5) capsules, got shape {obstacles.shape}")
        obstacles = np.ascontiguousarray(obstacles)
        if n_obstacles is None:
            n_obstacles = np.full(E, obstacles.shape[1], dtype=np.int64)
        n_obstacles = np.ascontiguousarray(np.broadcast_to(np.asarray(n_obstacles, dtype=np.int64), (E,)))
        if np.any(n_obstacles < 0) or np.any(n_obstacles > obstacles.shape[1]):
            raise ValueError(f"n_obstacles must be in 0..{obstacles.shape[1]}, got {n_obstacles.tolist()}")
        use_robot = bool(p.avoid_robot) and robot_pos is not None
        robot_pos = self._zeros_e2 if robot_pos is None else np.ascontiguousarray(robot_pos, dtype=np.float64)
        robot_vel = self._zeros_e2 if robot_vel is None else np.ascontiguousarray(robot_vel, dtype=np.float64)
        if robot_pos.shape != (E, 2) or robot_vel.shape != (E, 2):
            raise ValueError(f"robot_pos and robot_vel must be ({E}, 2), got {robot_pos.shape} and {robot_vel.shape}")
        kernel = _step_envs_parallel if self.parallel else _step_envs_serial
        kernel(self.pos, self.vel, self.wp, self._heading, self.routes, self.route_len, obstacles, n_obstacles,
               robot_pos, robot_vel, float(robot_radius), use_robot, n_sub, h, p.desired_speed,
               p.max_speed_factor * p.desired_speed, p.radius, p.relaxation_time, p.force_desired,
               p.force_social, p.lambda_importance, p.gamma, p.n, p.n_prime, p.neighbor_range,
               p.force_obstacle, p.sigma_obstacle, p.robot_diff_scale, p.heading_min_speed)


def spawn_positions(scenario, picked: list[tuple[int, int]], rng: np.random.Generator) -> np.ndarray:
    """Start positions (P, 2) of the picked ``(group, member)`` pedestrians, as PEDSIM places a cluster:
    uniform in the group's dx x dy rectangle around (x, y). One ``rng.uniform`` draw of (P, 2)."""
    P = len(picked)
    centre = np.array([[scenario.pedestrian_groups[g].x, scenario.pedestrian_groups[g].y] for g, _ in picked],
                      dtype=np.float64).reshape(P, 2)
    size = np.array([[scenario.pedestrian_groups[g].dx, scenario.pedestrian_groups[g].dy] for g, _ in picked],
                    dtype=np.float64).reshape(P, 2)
    return centre + rng.uniform(-0.5, 0.5, size=(P, 2)) * size
