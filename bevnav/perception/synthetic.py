"""Synthetic depth-camera clouds for tests, benchmarks and pictures (no simulator needed).

A camera 0.3 m above the floor looks along +x with an 85 x 58 deg field of view (RealSense
D435-like) into a room of walls and boxes (vertical prisms). Random rays return their first hit
within 10 m: a wall or box face (below the prism's top) or the floor; ``n`` of the hits are
kept (a downsampled depth image), floor hits included (the crop drops them). If fewer rays
hit, the rest are padding rows ``(0, 0, 0)``, as in the env's clouds.
"""

from __future__ import annotations

import numpy as np


def _segments(rng: np.random.Generator, n_boxes: int):
    """Wall segments (x0, y0, x1, y1, height): a room around the robot and some boxes."""
    half_x, half_y = rng.uniform(4.0, 9.0), rng.uniform(3.0, 8.0)
    cx = rng.uniform(0.0, half_x - 1.0)
    corners = np.array([[cx - half_x, -half_y], [cx + half_x, -half_y],
                        [cx + half_x, half_y], [cx - half_x, half_y]])
    segs = [(*corners[i], *corners[(i + 1) % 4], 2.5) for i in range(4)]
    for _ in range(n_boxes):
        bx, by = rng.uniform(1.0, cx + half_x - 0.5), rng.uniform(-half_y + 0.5, half_y - 0.5)
        hx, hy, h = rng.uniform(0.15, 0.5), rng.uniform(0.15, 0.5), rng.uniform(0.3, 1.5)
        c = np.array([[bx - hx, by - hy], [bx + hx, by - hy], [bx + hx, by + hy], [bx - hx, by + hy]])
        segs += [(*c[i], *c[(i + 1) % 4], h) for i in range(4)]
    return np.array(segs, dtype=np.float64)


def synthetic_cloud(rng: np.random.Generator | int = 0, n: int = 1024, n_boxes: int = 4,
                    camera_height: float = 0.3, max_range: float = 10.0,
                    floor: bool = True) -> np.ndarray:
    """One float32 ``(n, 3)`` cloud in base_link, padded with ``(0, 0, 0)`` rows.

    ``floor=False`` keeps only wall and box hits: every point lands in the grid, the densest
    (slowest for sparse convolution) clouds a 1024-point sensor gives; benchmarks use it.
    """
    rng = np.random.default_rng(rng)
    segs = _segments(rng, n_boxes)
    rays = 2 * n
    yaw = rng.uniform(-np.radians(42.5), np.radians(42.5), rays)
    pitch = rng.uniform(-np.radians(29.0), np.radians(29.0), rays)
    d = np.stack([np.cos(yaw), np.sin(yaw)], 1)  # (n, 2) horizontal direction
    # ray-segment intersection: t * d = p0 + u * (p1 - p0), t > 0, 0 <= u <= 1
    p0, e = segs[:, :2], segs[:, 2:4] - segs[:, :2]
    den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (p0[None, :, 0] * e[None, :, 1] - p0[None, :, 1] * e[None, :, 0]) / den
        u = (p0[None, :, 0] * d[:, None, 1] - p0[None, :, 1] * d[:, None, 0]) / den
    z_hit = camera_height + t * np.tan(pitch)[:, None]
    ok = (t > 1e-6) & (u >= 0) & (u <= 1) & (z_hit >= 0) & (z_hit <= segs[None, :, 4])
    t = np.where(ok, t, np.inf).min(1)
    # floor hit for rays looking down, when nearer than any wall
    t_floor = np.where(pitch < 0, camera_height / np.tan(-np.minimum(pitch, -1e-9)), np.inf)
    t = np.minimum(t, t_floor)
    hit = (t < max_range) & (floor | (t < t_floor))
    xy = d * np.where(hit, t, 0)[:, None]
    z = np.where(hit, np.maximum(camera_height + t * np.tan(pitch), 0.0), 0.0)
    z = np.where(t == t_floor, 0.0, z)
    hits = np.concatenate([xy, z[:, None]], 1)[hit]
    cloud = np.zeros((n, 3))
    keep = rng.permutation(len(hits))[:n]
    cloud[:len(keep)] = hits[keep]
    return cloud.astype(np.float32)


def synthetic_batch(batch: int, seed: int = 0, n: int = 1024, floor: bool = True) -> np.ndarray:
    """``(batch, n, 3)`` float32 clouds from independent rooms."""
    rng = np.random.default_rng(seed)
    return np.stack([synthetic_cloud(rng, n, floor=floor) for _ in range(batch)])
