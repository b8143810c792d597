"""Range sensors: a RealSense D435i-like depth camera and a Velodyne VLP-16-like lidar.

Both are tables of rays (see :mod:`bevnav.sim.geometry`): per column an azimuth, per ray a
slope ``k`` (height gained per metre of horizontal travel) and a ``scale`` that turns the
horizontal hit distance ``t`` into what the sensor measures (camera: optical-axis depth;
lidar: range along the beam). The cloud is returned in base_link (REP-103: x forward,
y left, z up), floor returns removed, randomly downsampled to a fixed number of points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from bevnav.jit import njit, prange  # noqa: F401 - prange runs serially in the serial compilation

from bevnav.robot.sensors import D435, SENSORS, VLP16, SensorConfig, get_sensor  # noqa: F401 - re-exported
from bevnav.sim.geometry import PARALLEL_MIN_ENVS, cast_rays


@dataclass(frozen=True)
class RayTable:
    az: np.ndarray  # (C,) azimuth of each column, sensor frame, CCW from x
    slope: np.ndarray  # (C, R)
    scale: np.ndarray  # (C, R) measurement per metre of horizontal distance
    max_t: float  # farthest horizontal distance a valid return can have


def ray_table(cfg: SensorConfig) -> RayTable:
    """The sensor's rays. Camera rows run top to bottom and columns left to right (image order)."""
    C, R = cfg.columns, cfg.rows
    if cfg.kind == "camera":
        fx = (C / 2) / math.tan(cfg.hfov / 2)
        fy = (R / 2) / math.tan(cfg.vfov / 2)
        yu = -((np.arange(C) + 0.5) - C / 2) / fx  # left of the axis is +y (REP-103)
        zv = -((np.arange(R) + 0.5) - R / 2) / fy  # image row 0 is the top
        norm = np.sqrt(1.0 + yu**2)  # horizontal length per unit of depth
        az = np.arctan(yu)
        slope = zv[None, :] / norm[:, None]
        scale = np.repeat((1.0 / norm)[:, None], R, axis=1)  # depth = t / norm
        max_t = cfg.max_range * float(norm.max())
    elif cfg.kind == "lidar":
        az = np.linspace(-cfg.hfov / 2, cfg.hfov / 2, C) if C > 1 else np.zeros(1)
        elev = np.linspace(-cfg.vfov / 2, cfg.vfov / 2, R) if R > 1 else np.zeros(1)
        slope = np.repeat(np.tan(elev)[None, :], C, axis=0)
        scale = np.sqrt(1.0 + slope**2)  # range = t * sqrt(1 + k^2)
        max_t = cfg.max_range
    else:
        raise ValueError(f"sensor.kind: unknown kind {cfg.kind!r} (camera or lidar)")
    return RayTable(az=np.ascontiguousarray(az, np.float64), slope=np.ascontiguousarray(slope, np.float64),
                    scale=np.ascontiguousarray(scale, np.float64), max_t=float(max_t))


def _finish(t, az, slope, scale, h0, mx, my, rmin, rmax, noise_std, floor_z, seeds, num_points,
            points, depth, want_depth):
    """Hit distances -> base_link points -> fixed-size random sample -> measurement noise.

    Noise is added along each sampled ray (to the depth for a camera, the range for a lidar)
    after sampling, so only ``num_points`` normals are drawn per cloud; validity (range limits,
    floor) is decided on the noiseless measurement, which differs only in a 1-sigma band at the
    range limits. The depth image gets its own per-pixel noise.
    Randomness: numba's generator, reseeded per env from ``seeds`` (drawn by the caller from
    that env's numpy Generator), so every env's draws are its own and reproducible.
    """
    E, C, R = t.shape
    for e in prange(E):
        np.random.seed(seeds[e])
        ray = np.empty(C * R, np.int64)  # valid rays as c * R + r
        n = 0
        for c in range(C):
            for r in range(R):
                tt = t[e, c, r]
                k = slope[c, r]
                if not (tt < np.inf):
                    if want_depth:
                        depth[e, r, c] = 0.0  # RealSense convention: 0 = no return
                    continue
                m = tt * scale[c, r]
                if want_depth:
                    mn = m + noise_std * np.random.standard_normal()
                    depth[e, r, c] = mn if rmin <= mn <= rmax else 0.0
                if m < rmin or m > rmax or h0 + k * tt < floor_z:
                    continue  # out of range, or a floor return
                ray[n] = c * R + r
                n += 1
        if n == 0:
            points[e, :, :] = 0.0
            continue
        if n >= num_points:
            # partial Fisher-Yates: a uniform sample without replacement
            for i in range(num_points):
                j = i + np.random.randint(n - i)
                ray[i], ray[j] = ray[j], ray[i]
        else:
            # fewer returns than points: keep every return once, fill with random repeats
            for i in range(n, num_points):
                ray[i] = ray[np.random.randint(n)]
        for i in range(num_points):
            c, r = ray[i] // R, ray[i] % R
            k = slope[c, r]
            tn = t[e, c, r] * (1.0 + noise_std * np.random.standard_normal() / (t[e, c, r] * scale[c, r]))
            if h0 + k * tn < floor_z:
                tn = t[e, c, r]  # keep floor-filtered points above the floor after noise
            points[e, i, 0] = mx + tn * math.cos(az[c])
            points[e, i, 1] = my + tn * math.sin(az[c])
            points[e, i, 2] = h0 + k * tn


_finish_serial = njit(cache=True)(_finish)
_finish_parallel = njit(cache=True, parallel=True)(_finish)


class Sensor:
    """Casts a sensor's rays in a batch of worlds and returns base_link clouds (and depth images)."""

    def __init__(self, cfg: SensorConfig | str):
        self.cfg = get_sensor(cfg)
        self.rays = ray_table(self.cfg)

    def cast(self, poses, boxes, nb, cyls, nc):
        """Hit distances (E, C, R) from robot poses (E, 3) = x, y, yaw."""
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        mx, my, _ = self.cfg.mount
        origin = np.stack([poses[:, 0] + c * mx - s * my, poses[:, 1] + s * mx + c * my], axis=1)
        return cast_rays(origin, poses[:, 2].copy(), float(self.cfg.mount[2]), self.rays.az, self.rays.slope,
                         self.rays.max_t, boxes, nb, cyls, nc)

    def observe(self, poses, boxes, nb, cyls, nc, seeds, depth_image: bool = False):
        """Points (E, num_points, 3) float32 in base_link, and depth (E, rows, columns) or None."""
        t = self.cast(poses, boxes, nb, cyls, nc)
        E = poses.shape[0]
        cfg = self.cfg
        points = np.empty((E, cfg.num_points, 3), np.float32)
        depth = np.zeros((E, cfg.rows, cfg.columns), np.float32) if depth_image else np.zeros((1, 1, 1), np.float32)
        kernel = _finish_parallel if E >= PARALLEL_MIN_ENVS else _finish_serial
        kernel(t, self.rays.az, self.rays.slope, self.rays.scale, float(cfg.mount[2]), float(cfg.mount[0]),
                float(cfg.mount[1]), cfg.min_range, cfg.max_range, cfg.noise_std, cfg.floor_z,
                np.asarray(seeds, np.int64), cfg.num_points, points, depth, depth_image)
        return points, (depth if depth_image else None)
