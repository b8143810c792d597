"""The robot's body: its size and collision models, unicycle kinematics, the base_link and
world frames, and the action <-> velocity map (DESIGN.md). numpy only: the simulator, the
envs and the robot side (:mod:`bevnav.deploy`, :mod:`bevnav.ros`) all read it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RobotConfig:
    """Pioneer 3-DX-sized unicycle. The footprint is a disc about base_link (the wheel axle):
    0.3 m ~ the P3-DX's circumscribed radius about its footprint centre (0.29 m; DRL-VO also
    uses 0.3). Prisms whose bottom lies above ``height`` pass over the robot.

    ``footprint = (x_min, x_max, y_min, y_max)`` in base_link makes collisions (and the
    clearances in the env's info) use that rectangle instead of the disc: :data:`P3DX_FOOTPRINT`
    is the P3-DX's own (shared/worlds/square_world.toml [robot]), 0.38 m wide where the disc is
    0.6. Spawning, the planner and the crowd's view of the robot keep the disc."""

    radius: float = 0.3
    height: float = 0.4
    footprint: tuple[float, float, float, float] | None = None
    dt: float = 0.1  # control period, s
    max_v: float = 1.0  # m/s
    max_w: float = 1.0  # rad/s


P3DX_FOOTPRINT = (-0.2661, 0.1761, -0.1906, 0.1906)  # chassis + top plate, base_link (x forward)


#: collision models by name: the 0.3 m disc about base_link (the default) or the P3-DX rectangle
COLLISION_MODELS = {"disc": RobotConfig(), "footprint": RobotConfig(footprint=P3DX_FOOTPRINT)}
#: m/s: a robot slower than this counts as stopped (the evaluation's time stopped, the stall penalty)
STOPPED_SPEED = 0.05


def robot_config(collision: str = "disc") -> RobotConfig:
    """The :class:`RobotConfig` of a collision model in :data:`COLLISION_MODELS`."""
    if collision not in COLLISION_MODELS:
        raise ValueError(f"collision: unknown collision model {collision!r} (choose from {', '.join(COLLISION_MODELS)})")
    return COLLISION_MODELS[collision]


def wrap_angle(a):
    """Angles (radians, scalar or array) into [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def integrate_unicycle(pose: np.ndarray, v: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """Exact unicycle motion over dt with constant (v, w): arcs, straight lines when w ~ 0."""
    x, y, th = pose[:, 0], pose[:, 1], pose[:, 2]
    straight = np.abs(w) < 1e-9
    w_safe = np.where(straight, 1.0, w)
    th1 = th + w * dt
    dx = np.where(straight, v * dt * np.cos(th), v / w_safe * (np.sin(th1) - np.sin(th)))
    dy = np.where(straight, v * dt * np.sin(th), -v / w_safe * (np.cos(th1) - np.cos(th)))
    return np.stack([x + dx, y + dy, wrap_angle(th1)], axis=1)


def goal_polar(pose: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """``(E, 2)`` distance (m) and heading error (rad, in [-pi, pi]) of goals ``(E, 2)`` seen
    from robot poses ``(E, 3)`` = (x, y, yaw); 1-d inputs count as one env."""
    pose, goal = np.atleast_2d(np.asarray(pose, np.float64)), np.atleast_2d(np.asarray(goal, np.float64))
    d = goal - pose[:, :2]
    head = np.arctan2(d[:, 1], d[:, 0]) - pose[:, 2]
    head = wrap_angle(head)
    return np.stack([np.hypot(d[:, 0], d[:, 1]), head], axis=1)


def to_world(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """base_link ``points (..., N, 3)`` of robots at ``pose (..., 3)`` (the same leading shape,
    or one that broadcasts; ``(N, 3)`` with ``(3,)``) into the world frame."""
    c, s = np.cos(pose[..., 2, None]), np.sin(pose[..., 2, None])
    x, y = points[..., 0], points[..., 1]
    return np.stack([pose[..., 0, None] + c * x - s * y, pose[..., 1, None] + s * x + c * y, points[..., 2]], axis=-1)


def to_base(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """World ``points (..., N, 3)`` into the base_link of robots at ``pose (..., 3)``."""
    c, s = np.cos(pose[..., 2, None]), np.sin(pose[..., 2, None])
    dx, dy = points[..., 0] - pose[..., 0, None], points[..., 1] - pose[..., 1, None]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, points[..., 2]], axis=-1)


def action_to_velocity(actions: np.ndarray, max_v: float, max_w: float) -> tuple[np.ndarray, np.ndarray]:
    """Actions ``(..., 2)`` in [-1, 1] -> linear ``v = (a0 + 1) / 2 * max_v`` and angular
    ``w = a1 * max_w`` (DESIGN.md); the env and the ROS node both map actions with this."""
    a = np.asarray(actions, dtype=np.float64)
    return (a[..., 0] + 1.0) / 2.0 * max_v, a[..., 1] * max_w


def velocity_to_action(v, w, max_v: float, max_w: float) -> np.ndarray:
    """The inverse of :func:`action_to_velocity`, clipped to [-1, 1] (``(..., 2)`` actions)."""
    a = np.stack([2.0 * np.asarray(v, np.float64) / max_v - 1.0, np.asarray(w, np.float64) / max_w], axis=-1)
    return np.clip(a, -1.0, 1.0)


def goal_observation(pose: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The observation's ``goal``: :func:`goal_polar` (distance, heading error)
    of goals ``(E, 2)`` from poses ``(E, 3)``, as float32."""
    out = goal_polar(pose, goal).astype(np.float32)
    out[:, 1] = np.clip(out[:, 1], -math.pi, math.pi)  # float32 rounding may step past pi
    return out
