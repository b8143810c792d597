"""Social-navigation metrics of episodes (definitions and sources: docs/reference.md,
"Social-navigation metrics"): Hall's proxemic zones around the nearest pedestrian (each zone's
share of the steps, entries into the intimate and personal zones), the minimum time-to-collision,
who closed the gap at a pedestrian collision, the robot's own motion (acceleration, jerk, path
irregularity, time stopped) and the path-length ratio."""

from __future__ import annotations

import numpy as np

from bevnav.robot.body import STOPPED_SPEED, wrap_angle

#: Hall's proxemic zones (Hall 1966, as social navigation benchmarks score them: Francis et al.
#: 2023, SocNavBench), on the free distance between the robot's body and the nearest
#: pedestrian's: intimate < 0.45 m, personal 0.45-1.2 m, social 1.2-3.6 m
PROXEMIC_ZONES = {"intimate": (0.0, 0.45), "personal": (0.45, 1.2), "social": (1.2, 3.6)}


def motion_metrics(trajectory, dt: float) -> dict:
    """The robot's motion from its positions every ``dt`` s: mean |acceleration| (m/s^2) and
    |jerk| (m/s^3) of the position's finite differences, path irregularity (rad/m: the turning of
    the direction of travel per metre, SocNavBench's), and the share of steps slower than
    :data:`STOPPED_SPEED`. NaN where the episode is too short for a difference."""
    p = np.asarray(trajectory, np.float64).reshape(-1, 2)
    vel = np.diff(p, axis=0) / dt
    acc = np.diff(vel, axis=0) / dt
    jerk = np.diff(acc, axis=0) / dt
    speed = np.hypot(*vel.T) if len(vel) else np.zeros(0)
    moving = vel[speed > STOPPED_SPEED]
    heading = np.arctan2(moving[:, 1], moving[:, 0])
    turns = np.abs(wrap_angle(np.diff(heading)))
    length = float(speed.sum() * dt)
    mean_norm = lambda x: float(np.mean(np.hypot(*x.T))) if len(x) else float("nan")
    return {"acceleration": mean_norm(acc), "jerk": mean_norm(jerk),
            "path_irregularity": float(turns.sum() / length) if length > 0.1 else float("nan"),
            "stopped_share": float(np.mean(speed < STOPPED_SPEED)) if len(speed) else float("nan")}


class ProxemicCounter:
    """Per env of a batch: the steps the nearest pedestrian spent in each zone of
    :data:`PROXEMIC_ZONES` and the entries into the intimate and the personal zone (or closer),
    over the current episode."""

    def __init__(self, num_envs: int):
        self.min_ttc = np.full(num_envs, np.inf)  # the episode's minimum time-to-collision (s)
        self.zone_steps = np.zeros((num_envs, len(PROXEMIC_ZONES)), np.int64)
        self.entries = np.zeros((num_envs, 2), np.int64)
        self.was_inside = np.zeros((num_envs, 2), bool)
        self.lo, self.hi = np.array(list(PROXEMIC_ZONES.values())).T  # (zones,) each

    def step(self, nearest: np.ndarray, resetting: np.ndarray, ttc: np.ndarray | None = None) -> None:
        """One step: ``nearest`` (E,) free distance to the nearest pedestrian; ``resetting`` (E,)
        envs whose step opened a new episode (their counts restart, this step is not counted);
        ``ttc`` (E,) this step's time-to-collision with the nearest-in-time pedestrian."""
        if ttc is not None:
            self.min_ttc = np.where(resetting, np.inf, np.minimum(self.min_ttc, ttc))
        self.zone_steps[resetting] = 0
        self.entries[resetting] = 0
        self.was_inside[resetting] = False
        d, live = nearest[:, None], ~resetting[:, None]
        self.zone_steps += live & (d >= self.lo) & (d < self.hi)
        inside = live & (d < self.hi[:2])  # inside the intimate, the personal zone (or closer)
        self.entries += inside & ~self.was_inside
        self.was_inside = inside

    def record(self, e: int, steps: int) -> dict:
        """Env ``e``'s episode of ``steps`` steps: :func:`proxemics_record`."""
        return {**proxemics_record(self.zone_steps[e], self.entries[e], steps), "min_ttc": float(self.min_ttc[e])}


def time_to_collision(rel_pos: np.ndarray, rel_vel: np.ndarray, radius: float) -> np.ndarray:
    """Seconds until two discs touch if both keep their velocities: ``rel_pos`` (..., 2) the other
    disc's centre from this one's, ``rel_vel`` (..., 2) its velocity relative to this one's,
    ``radius`` the sum of their radii. 0 when they overlap already, inf when they never touch
    (moving apart, or passing wide). The constant-velocity TTC of SocNavBench and Francis et al. 2023."""
    p, v = np.asarray(rel_pos, np.float64), np.asarray(rel_vel, np.float64)
    a, b = (v * v).sum(-1), (p * v).sum(-1)
    c = (p * p).sum(-1) - radius ** 2
    disc = b * b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
    return np.where(c <= 0, 0.0, np.where((b < 0) & (disc >= 0) & (a > 0), t, np.inf))


def gap_closer(rel_pos: np.ndarray, robot_vel: np.ndarray, pedestrian_vel: np.ndarray) -> str:
    """At a contact: ``"robot"`` when the robot's velocity toward the pedestrian (``rel_pos``:
    its centre from the robot's) was at least the pedestrian's toward the robot, else
    ``"pedestrian"``: who drove or walked into whom."""
    u = np.asarray(rel_pos, np.float64) / max(float(np.hypot(*rel_pos)), 1e-9)
    return "robot" if float(np.dot(robot_vel, u)) >= float(-np.dot(pedestrian_vel, u)) else "pedestrian"


def proxemics_record(zone_steps: np.ndarray, entries: np.ndarray, steps: int) -> dict:
    """One episode's proxemic record: each zone's share of its steps, and zone entries."""
    out = {f"{z}_share": float(k) / max(steps, 1) for z, k in zip(PROXEMIC_ZONES, zone_steps)}
    out.update(intimate_entries=int(entries[0]), personal_entries=int(entries[1]))
    return out


def social_metrics(episodes: list) -> dict:
    """Means over the episodes of the proxemic shares and zone entries (with pedestrians), the
    robot's acceleration, jerk, path irregularity and stopped share, and the path-length ratio
    (path / planner's shortest path) of the successful episodes, the minimum time-to-collision
    and who closed the gap at pedestrian collisions (``episodes``: evaluation's
    :class:`~bevnav.evaluate.EpisodeResult`). Definitions and sources: docs/reference.md,
    "Social-navigation metrics"."""
    mean = lambda xs: float(np.nanmean(xs)) if len(xs) and not np.all(np.isnan(xs)) else float("nan")
    out = {}
    prox = [e.proxemics for e in episodes if e.proxemics]
    for key in ([f"{z}_share" for z in PROXEMIC_ZONES] + ["intimate_entries", "personal_entries"]):
        out[f"proxemic_{key}"] = mean(np.array([p[key] for p in prox], np.float64))
    motion = [e.motion for e in episodes if e.motion]
    for key in ("acceleration", "jerk", "path_irregularity", "stopped_share"):
        out[key] = mean(np.array([m[key] for m in motion], np.float64))
    ratio = [e.path_length / e.optimal_path_length for e in episodes if e.success and e.optimal_path_length > 0]
    out["path_length_ratio"] = mean(np.array(ratio, np.float64))
    ttc = np.array([p["min_ttc"] for p in prox if "min_ttc" in p], np.float64)
    out["min_ttc"] = float(ttc.min()) if len(ttc) else float("nan")  # the closest call of all episodes
    out["median_min_ttc"] = float(np.median(ttc)) if len(ttc) else float("nan")  # inf: most never on a collision course
    if prox:  # who closed the gap at the pedestrian collisions, as fractions of all episodes
        for who in ("robot", "pedestrian"):
            out[f"{who}_closed_gap_rate"] = sum(getattr(e, "collision_closed_by", None) == who
                                                for e in episodes) / len(episodes)
    return out
