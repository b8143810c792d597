"""A Dynamic Window Approach local planner (Fox, Burgard and Thrun 1997) on the policy's own
observation: the base_link point cloud, the goal (distance, heading error) and the last
command. The classical baseline beside the learned policies, and BARN's reference planner.

Each step it samples (v, w) over the window the acceleration limits allow around the last
command, rolls each pair out as a constant-velocity arc for ``horizon`` seconds, drops the arcs
that come within the robot's radius (or ``DWAConfig.radius``) of a cloud point or cannot brake before one, and takes the
best of the rest by ``heading_weight * (pi - |goal bearing at the arc's end|) / pi +
clearance_weight * min(clearance, 1 m) + speed_weight * v / max_v`` (the original paper's
objective, each term in [0, 1]). When every arc is blocked it turns in place toward the goal.
The robot's limits are the env's (``RobotConfig``: v in [0, 1] m/s, w in [-1, 1] rad/s, 0.1 s);
it sees what the policy sees, so an obstacle that has left the camera's 85 deg is forgotten.

numpy and scipy's k-d tree only, as the rest of :mod:`bevnav.deploy` (no torch, no simulator): ``bevnav eval --planner dwa`` runs it in the
simulator, ``bevnav ros-node --planner dwa`` on a robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from bevnav.robot.body import RobotConfig, integrate_unicycle, wrap_angle


@dataclass(frozen=True)
class DWAConfig:
    """The planner's settings: first choices, but for ``radius`` and ``clearance_weight``, the best
    of a 6-point grid on 20 procedural clutter fields of the training seeds
    (experiments/dwa_tuning.py; benchmarks/results/dwa_tuning.json)."""

    v_samples: int = 9
    w_samples: int = 21
    horizon: float = 2.0  # s of arc rolled out
    step: float = 0.2  # s between the arc's checked poses
    acc_v: float = 2.0  # m/s^2: the window is +- acc * dt around the last command
    acc_w: float = 4.0  # rad/s^2
    margin: float = 0.05  # m of clearance kept beyond the radius
    #: the disc about base_link the arcs are checked with (m); None: the robot's (RobotConfig.radius,
    #: 0.3), which covers the P3-DX's footprint; 0.2 (the tuned value) lets it into gaps the
    #: footprint's 0.38 m width fits, and leaves its rear corners to the margin
    radius: float | None = 0.2
    max_z: float = 1.9  # points above this (base_link z) are not obstacles (the 2.1 m grid top)
    cell: float = 0.1  # m: points are merged into cells this size before the distance checks
    heading_weight: float = 0.8
    clearance_weight: float = 0.1
    speed_weight: float = 0.3


class DWAPlanner:
    """``planner(points, goal, prev_action) -> action`` in [-1, 1]^2, as the other runners of
    :mod:`bevnav.deploy.policy` (``prev_action`` is the last (v, w) in m/s and rad/s, as the
    observation holds it)."""

    name = "dwa"

    def __init__(self, cfg: DWAConfig = DWAConfig(), robot: RobotConfig = RobotConfig()):
        self.cfg, self.robot = cfg, robot
        self.radius = robot.radius if cfg.radius is None else cfg.radius
        t = np.arange(1, int(round(cfg.horizon / cfg.step)) + 1) * cfg.step
        self.t = t  # (T,) times of the checked poses

    def window(self, prev_action) -> tuple[np.ndarray, np.ndarray]:
        """The sampled (v, w) pairs, ``(K,)`` each, inside the limits and the dynamic window."""
        c, r = self.cfg, self.robot
        v0, w0 = (float(prev_action[0]), float(prev_action[1])) if prev_action is not None else (0.0, 0.0)
        dv, dw = c.acc_v * r.dt, c.acc_w * r.dt
        vs = np.linspace(max(0.0, v0 - dv), min(r.max_v, v0 + dv), c.v_samples)
        ws = np.linspace(max(-r.max_w, w0 - dw), min(r.max_w, w0 + dw), c.w_samples)
        v, w = np.meshgrid(vs, ws, indexing="ij")
        return v.ravel(), w.ravel()

    def arcs(self, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Poses ``(K, T, 3)`` (x, y, yaw in base_link) of constant (v, w) arcs from the origin,
        by the simulator's own kinematics (:func:`~bevnav.robot.body.integrate_unicycle`)."""
        K, T = len(v), len(self.t)
        poses = integrate_unicycle(np.zeros((K * T, 3)), np.repeat(v, T), np.repeat(w, T), np.tile(self.t, K))
        return poses.reshape(K, T, 3)

    def obstacles(self, points: np.ndarray) -> np.ndarray:
        """The cloud's obstacle points within the arcs' reach in 2D, merged into ``cell``-sized
        cells: ``(M, 2)``."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        reach = self.robot.max_v * self.cfg.horizon + self.radius + self.cfg.margin + self.cfg.cell
        keep = (np.abs(p).sum(1) > 0) & (p[:, 2] <= self.cfg.max_z)  # (0, 0, 0) rows are padding
        p = p[keep & (np.hypot(p[:, 0], p[:, 1]) <= reach)]  # what no arc can reach cannot block one
        if not len(p):
            return np.zeros((0, 2))
        return np.unique(np.floor(p[:, :2] / self.cfg.cell), axis=0) * self.cfg.cell + self.cfg.cell / 2

    def __call__(self, points, goal, prev_action) -> np.ndarray:
        c, r = self.cfg, self.robot
        v, w = self.window(prev_action)
        poses = self.arcs(v, w)  # (K, T, 3)
        obs = self.obstacles(points)
        if len(obs):
            d = cKDTree(obs).query(poses[..., :2].reshape(-1, 2))[0].reshape(poses.shape[:2])  # (K, T) nearest point
            clearance = d.min(axis=1) - self.radius  # (K,)
            # the first checked pose that touches: the arc length free before it
            touch = d < self.radius + c.margin
            first = np.where(touch.any(1), touch.argmax(1), len(self.t))
            free = v * np.where(first > 0, self.t[np.maximum(first - 1, 0)], 0.0)
            free = np.where(touch.any(1), free, np.inf)
        else:
            clearance = np.full(len(v), np.inf)
            free = np.full(len(v), np.inf)
        braking = v * v / (2.0 * c.acc_v)
        ok = (clearance > c.margin) & (braking <= free)
        gx, gy = float(goal[0]) * math.cos(float(goal[1])), float(goal[0]) * math.sin(float(goal[1]))
        if math.hypot(gx, gy) < v.max() * c.horizon:  # the goal within reach: score the closest approach
            gap = np.hypot(poses[..., 0] - gx, poses[..., 1] - gy).min(axis=1)
            heading = 1.0 - np.minimum(gap, 2.0) / 2.0
        else:  # the bearing of the goal from the arc's end
            end = poses[:, -1]
            bearing = np.abs(wrap_angle(np.arctan2(gy - end[:, 1], gx - end[:, 0]) - end[:, 2]))
            heading = (math.pi - bearing) / math.pi
        score = (c.heading_weight * heading + c.clearance_weight * np.minimum(clearance, 1.0)
                 + c.speed_weight * v / r.max_v)
        if not ok.any():  # boxed in: turn in place toward the goal
            return np.array([-1.0, float(np.clip(2.0 * float(goal[1]), -1.0, 1.0))])
        k = int(np.argmax(np.where(ok, score, -np.inf)))
        return np.array([2.0 * v[k] / r.max_v - 1.0, w[k] / r.max_w])
