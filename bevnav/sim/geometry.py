"""2.5D geometry kernels: distances to prisms and exact ray casts against them (numba).

Every obstacle is a vertical prism (DESIGN.md): an oriented box ``(cx, cy, yaw, hx, hy, z0, z1)``
(half extents ``hx``, ``hy``) or a cylinder ``(cx, cy, r, z0, z1)``. A sensor ray that leaves a
point at height ``h0`` with horizontal unit direction ``u`` rises ``k`` metres per metre of
horizontal travel, so its height is ``z(t) = h0 + k t`` at horizontal distance ``t``. Pinhole
cameras (no roll) and spinning lidars both have this form: every ray of one image column
(one lidar azimuth) shares ``u``. The cast therefore runs in two stages per column:

1. 2D: intersect the column's horizontal ray with every prism footprint -> intervals
   ``[t_in, t_out]``; sort them by ``t_in``.
2. Per row: walk the sorted intervals; the ray hits a prism at the first ``t`` in
   ``[t_in, t_out]`` where ``z0 <= z(t) <= z1`` (its side, its top, or its underside). The floor
   (``z = 0``) ends every descending ray at ``t = -h0 / k``.

This is exact for prisms and costs O(columns x prisms + rays x intervals-per-column) instead
of O(rays x prisms). Arrays are batched over environments: ``boxes (E, NB, 7)`` with ``nb (E,)``
valid rows each, likewise cylinders. Kernels are written in numba because no library casts
rays against analytic prisms in batches; ``cache=True`` keeps compiled code between runs.
"""

from __future__ import annotations

import math

import numpy as np
from bevnav.jit import njit, prange

INF = np.inf


# --------------------------------------------------------------------------------------
# Signed distances in 2D (negative inside)
# --------------------------------------------------------------------------------------
def wall_box(x1: float, y1: float, x2: float, y2: float, thickness: float, z0: float, height: float) -> list:
    """A wall segment as a box row (:data:`~bevnav.sim.scenario.BOX_COLS`): centre, the segment's
    heading, half length and half thickness, bottom and top."""
    return [(x1 + x2) / 2, (y1 + y2) / 2, math.atan2(y2 - y1, x2 - x1), math.hypot(x2 - x1, y2 - y1) / 2,
            thickness / 2, z0, z0 + height]


@njit(cache=True, inline="always")
def box_sdf(px, py, cx, cy, yaw, hx, hy):
    """Signed distance from (px, py) to an oriented rectangle's boundary (negative inside)."""
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = px - cx, py - cy
    qx = abs(dx * c + dy * s) - hx
    qy = abs(-dx * s + dy * c) - hy
    ox, oy = max(qx, 0.0), max(qy, 0.0)
    return math.sqrt(ox * ox + oy * oy) + min(max(qx, qy), 0.0)


@njit(cache=True, inline="always")
def circle_sdf(px, py, cx, cy, r):
    return math.hypot(px - cx, py - cy) - r


@njit(cache=True)
def clearance(points, boxes, nb, cyls, nc, max_z0):
    """Distance from each point to the nearest prism whose bottom is below ``max_z0``.

    points: (E, Q, 2); boxes (E, NB, 7), nb (E,); cyls (E, NC, 5), nc (E,).
    Returns (E, Q) signed distances (negative: the point is inside a prism); inf if none.
    """
    E, Q = points.shape[0], points.shape[1]
    out = np.full((E, Q), INF)
    for e in range(E):
        for q in range(Q):
            px, py = points[e, q, 0], points[e, q, 1]
            best = INF
            for i in range(nb[e]):
                b = boxes[e, i]
                if b[5] >= max_z0:
                    continue
                d = box_sdf(px, py, b[0], b[1], b[2], b[3], b[4])
                if d < best:
                    best = d
            for i in range(nc[e]):
                cy = cyls[e, i]
                if cy[3] >= max_z0:
                    continue
                d = circle_sdf(px, py, cy[0], cy[1], cy[2])
                if d < best:
                    best = d
            out[e, q] = best
    return out


@njit(cache=True, inline="always")
def _rect_rect_sdf(ax, ay, ayaw, ahx, ahy, bx, by, byaw, bhx, bhy):
    """Signed distance between two oriented rectangles: their gap when apart (the nearest of
    each one's corners to the other: exact for convex polygons), minus the smallest separating-
    axis overlap when they intersect."""
    ca, sa, cb, sb = math.cos(ayaw), math.sin(ayaw), math.cos(byaw), math.sin(byaw)
    dx, dy = bx - ax, by - ay
    pen = INF
    for ux, uy in ((ca, sa), (-sa, ca), (cb, sb), (-sb, cb)):  # the 4 SAT axes: both rectangles' sides
        ra = ahx * abs(ux * ca + uy * sa) + ahy * abs(-ux * sa + uy * ca)
        rb = bhx * abs(ux * cb + uy * sb) + bhy * abs(-ux * sb + uy * cb)
        overlap = ra + rb - abs(dx * ux + dy * uy)
        if overlap < pen:
            pen = overlap
    if pen > 0.0:  # no separating axis: they intersect
        return -pen
    best = INF
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            d = min(box_sdf(ax + sx * ahx * ca - sy * ahy * sa, ay + sx * ahx * sa + sy * ahy * ca, bx, by, byaw, bhx, bhy),
                    box_sdf(bx + sx * bhx * cb - sy * bhy * sb, by + sx * bhx * sb + sy * bhy * cb, ax, ay, ayaw, ahx, ahy))
            if d < best:
                best = d
    return best


@njit(cache=True)
def footprint_clearance(poses, footprint, boxes, nb, cyls, nc, max_z0):
    """Signed distance from each robot's rectangular footprint to the nearest prism whose bottom
    is below ``max_z0`` (negative: overlap).

    poses (E, 3) = x, y, yaw of base_link; footprint = (x_min, x_max, y_min, y_max) in base_link;
    boxes, nb, cyls, nc as in :func:`clearance`. Returns (E,); inf with no prism.
    """
    E = poses.shape[0]
    out = np.full(E, INF)
    fcx, fcy = 0.5 * (footprint[0] + footprint[1]), 0.5 * (footprint[2] + footprint[3])
    fhx, fhy = 0.5 * (footprint[1] - footprint[0]), 0.5 * (footprint[3] - footprint[2])
    for e in range(E):
        x, y, yaw = poses[e, 0], poses[e, 1], poses[e, 2]
        c, s = math.cos(yaw), math.sin(yaw)
        rx, ry = x + fcx * c - fcy * s, y + fcx * s + fcy * c  # footprint centre in the world
        best = INF
        for i in range(nb[e]):
            b = boxes[e, i]
            if b[5] >= max_z0:
                continue
            d = _rect_rect_sdf(rx, ry, yaw, fhx, fhy, b[0], b[1], b[2], b[3], b[4])
            if d < best:
                best = d
        for i in range(nc[e]):
            cy = cyls[e, i]
            if cy[3] >= max_z0:
                continue
            d = box_sdf(cy[0], cy[1], rx, ry, yaw, fhx, fhy) - cy[2]  # circle centre to the rectangle
            if d < best:
                best = d
        out[e] = best
    return out


# --------------------------------------------------------------------------------------
# 2D ray vs footprint intervals
# --------------------------------------------------------------------------------------
@njit(cache=True)
def points_on_cylinders(poses, points, cyls, margin, min_z):
    """(E, C) how many of each env's cloud points lie on each of its cylinders: within ``margin``
    of the side and of the height span, and not below ``min_z``.

    poses (E, 3) = x, y, yaw of the frame the points (E, N, 3) are in; cyls (E, C, 5) in the
    world frame. Written in numba: the vectorised numpy form builds (E, C, N) temporaries and
    costs several times a whole sensor cast per step.
    """
    E, N, C = points.shape[0], points.shape[1], cyls.shape[1]
    out = np.zeros((E, C), np.int64)
    for e in range(E):
        x, y, c, s = poses[e, 0], poses[e, 1], math.cos(poses[e, 2]), math.sin(poses[e, 2])
        for n in range(N):
            pz = points[e, n, 2]
            if pz < min_z:
                continue
            wx = x + c * points[e, n, 0] - s * points[e, n, 1]
            wy = y + s * points[e, n, 0] + c * points[e, n, 1]
            for i in range(C):
                cy = cyls[e, i]
                r = cy[2] + margin
                dx, dy = wx - cy[0], wy - cy[1]
                if dx * dx + dy * dy <= r * r and cy[3] - margin <= pz <= cy[4] + margin:
                    out[e, i] += 1
    return out


@njit(cache=True, inline="always")
def ray_box_2d(ox, oy, ux, uy, cx, cy, yaw, hx, hy):
    """Interval [t_in, t_out] of the ray o + t u inside an oriented rectangle (t_in > t_out: miss)."""
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = ox - cx, oy - cy
    lx, ly = dx * c + dy * s, -dx * s + dy * c  # origin in the box frame
    vx, vy = ux * c + uy * s, -ux * s + uy * c  # direction in the box frame
    t_in, t_out = _slab(lx, vx, hx, -INF, INF)
    return _slab(ly, vy, hy, t_in, t_out)


@njit(cache=True, inline="always")
def _slab(o, v, h, t_in, t_out):
    """Clip [t_in, t_out] to where o + t v lies in [-h, h] (one axis of the slab method)."""
    if abs(v) < 1e-12:
        return (t_in, t_out) if abs(o) <= h else (1.0, -1.0)
    a, b = (-h - o) / v, (h - o) / v
    if a > b:
        a, b = b, a
    return max(t_in, a), min(t_out, b)


@njit(cache=True, inline="always")
def ray_circle_2d(ox, oy, ux, uy, cx, cy, r):
    dx, dy = ox - cx, oy - cy
    b = dx * ux + dy * uy
    disc = b * b - (dx * dx + dy * dy - r * r)
    if disc < 0.0:
        return 1.0, -1.0
    sq = math.sqrt(disc)
    return -b - sq, -b + sq


@njit(cache=True, inline="always")
def height_hit(t_in, t_out, z0, z1, h0, k):
    """First t in [max(t_in, 0), t_out] with z0 <= h0 + k t <= z1, or inf."""
    lo, hi = max(t_in, 0.0), t_out
    if k == 0.0:
        if h0 < z0 or h0 > z1:
            return INF
    elif k > 0.0:
        lo = max(lo, (z0 - h0) / k)
        hi = min(hi, (z1 - h0) / k)
    else:
        lo = max(lo, (z1 - h0) / k)
        hi = min(hi, (z0 - h0) / k)
    return lo if lo <= hi else INF


@njit(cache=True, inline="always")
def _visible(dx, dy, rad, heading, az_lo, az_hi, max_t):
    """Can a ray with azimuth in [az_lo, az_hi] (relative to heading) and horizontal reach
    max_t hit a footprint whose bounding circle has centre (dx, dy) relative to the sensor?"""
    d = math.hypot(dx, dy)
    if d - rad >= max_t:
        return False
    if d <= rad:
        return True
    rel = math.atan2(dy, dx) - heading - 0.5 * (az_lo + az_hi)
    rel = (rel + math.pi) % (2.0 * math.pi) - math.pi
    return abs(rel) <= 0.5 * (az_hi - az_lo) + math.asin(rad / d) + 1e-9


# --------------------------------------------------------------------------------------
# Batched cast
# --------------------------------------------------------------------------------------
def _cast_rays(origin, heading, h0, col_az, slope, max_t, boxes, nb, cyls, nc):
    """Horizontal hit distance of every ray of every env (floor included).

    origin (E, 2) sensor position in the world; heading (E,) sensor yaw; h0 sensor height;
    col_az (C,) column azimuths in the sensor frame; slope (C, R) dz per metre of horizontal
    travel; max_t: ignore hits farther than this horizontally. Returns t (E, C, R), inf = no hit.
    """
    E = origin.shape[0]
    C, R = slope.shape
    out = np.full((E, C, R), INF)
    az_lo, az_hi = col_az.min(), col_az.max()
    for e in prange(E):
        ox, oy = origin[e, 0], origin[e, 1]
        # Cull prisms that no ray can hit: bounding circle beyond max_t or outside the columns'
        # azimuth range [az_lo, az_hi] (widened by the circle's angular radius).
        cand_b = np.empty(nb[e], np.int64)
        n_b = 0
        for i in range(nb[e]):
            b = boxes[e, i]
            if _visible(b[0] - ox, b[1] - oy, math.hypot(b[3], b[4]), heading[e], az_lo, az_hi, max_t):
                cand_b[n_b] = i
                n_b += 1
        cand_c = np.empty(nc[e], np.int64)
        n_c = 0
        for i in range(nc[e]):
            cy = cyls[e, i]
            if _visible(cy[0] - ox, cy[1] - oy, cy[2], heading[e], az_lo, az_hi, max_t):
                cand_c[n_c] = i
                n_c += 1
        t_in = np.empty(n_b + n_c)
        t_out = np.empty(n_b + n_c)
        z0 = np.empty(n_b + n_c)
        z1 = np.empty(n_b + n_c)
        for c in range(C):
            a = heading[e] + col_az[c]
            ux, uy = math.cos(a), math.sin(a)
            m = 0
            for j in range(n_b):
                b = boxes[e, cand_b[j]]
                ti, to = ray_box_2d(ox, oy, ux, uy, b[0], b[1], b[2], b[3], b[4])
                if ti <= to and to >= 0.0 and ti < max_t:
                    t_in[m], t_out[m], z0[m], z1[m] = ti, to, b[5], b[6]
                    m += 1
            for j in range(n_c):
                cy = cyls[e, cand_c[j]]
                ti, to = ray_circle_2d(ox, oy, ux, uy, cy[0], cy[1], cy[2])
                if ti <= to and to >= 0.0 and ti < max_t:
                    t_in[m], t_out[m], z0[m], z1[m] = ti, to, cy[3], cy[4]
                    m += 1
            # insertion sort of the m intervals by t_in (m is small)
            for i in range(1, m):
                a0, a1, a2, a3 = t_in[i], t_out[i], z0[i], z1[i]
                j = i - 1
                while j >= 0 and t_in[j] > a0:
                    t_in[j + 1], t_out[j + 1], z0[j + 1], z1[j + 1] = t_in[j], t_out[j], z0[j], z1[j]
                    j -= 1
                t_in[j + 1], t_out[j + 1], z0[j + 1], z1[j + 1] = a0, a1, a2, a3
            for r in range(R):
                k = slope[c, r]
                best = -h0 / k if k < 0.0 else INF  # the floor
                for i in range(m):
                    if t_in[i] >= best:
                        break
                    t = height_hit(t_in[i], t_out[i], z0[i], z1[i], h0, k)
                    if t < best:
                        best = t
                out[e, c, r] = best if best <= max_t else INF
    return out


# Two compilations of one kernel: threads pay off only for batches (with one env the
# thread-pool hand-off costs more than the work, and far more when the cores are busy).
_cast_rays_serial = njit(cache=True)(_cast_rays)
_cast_rays_parallel = njit(cache=True, parallel=True)(_cast_rays)
PARALLEL_MIN_ENVS = 4


def cast_rays(origin, heading, h0, col_az, slope, max_t, boxes, nb, cyls, nc):
    """Horizontal hit distance of every ray of every env (floor included); see ``_cast_rays``."""
    kernel = _cast_rays_parallel if origin.shape[0] >= PARALLEL_MIN_ENVS else _cast_rays_serial
    return kernel(origin, heading, h0, col_az, slope, max_t, boxes, nb, cyls, nc)


def brute_force_cast(origin, heading, h0, az, k, boxes, cyls, step=0.002, max_t=12.0):
    """Reference 3D ray march for tests: first horizontal distance where the ray is inside a
    prism or below the floor, sampled every ``step`` metres (plain numpy, slow)."""
    a = heading + az
    t = np.arange(0.0, max_t, step)
    x, y, z = origin[0] + t * np.cos(a), origin[1] + t * np.sin(a), h0 + k * t
    inside = z <= 0.0
    for b in boxes:
        c, s = np.cos(b[2]), np.sin(b[2])
        lx, ly = (x - b[0]) * c + (y - b[1]) * s, -(x - b[0]) * s + (y - b[1]) * c
        inside |= (np.abs(lx) <= b[3]) & (np.abs(ly) <= b[4]) & (z >= b[5]) & (z <= b[6])
    for cy in cyls:
        inside |= (np.hypot(x - cy[0], y - cy[1]) <= cy[2]) & (z >= cy[3]) & (z <= cy[4])
    idx = np.flatnonzero(inside)
    return float(t[idx[0]]) if idx.size else np.inf


def capsules_from_prisms(boxes: np.ndarray, cylinders: np.ndarray, max_z0: float = 1.7) -> np.ndarray:
    """Static obstacles as capsules (S, 5) x1, y1, x2, y2, radius for the crowd.

    boxes: (N, 7) oriented boxes cx, cy, yaw, hx, hy, z0, z1 (half extents); cylinders: (M, 5)
    cx, cy, r, z0, z1. A box becomes the segment along its long axis shortened by the short
    half-extent, with radius = the short half-extent (exact on the long faces, rounded
    corners); a cylinder a zero-length segment with its radius. Prisms whose bottom
    z0 >= max_z0 (above a pedestrian's head) are skipped.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    cylinders = np.asarray(cylinders, dtype=np.float64).reshape(-1, 5)
    b = boxes[boxes[:, 5] < max_z0]
    c = cylinders[cylinders[:, 3] < max_z0]
    cx, cy, yaw, hx, hy = b[:, 0], b[:, 1], b[:, 2], b[:, 3], b[:, 4]
    along_x = hx >= hy
    # unit vector of the long axis: the box's x axis, or its y axis when hy > hx
    ux = np.where(along_x, np.cos(yaw), -np.sin(yaw))
    uy = np.where(along_x, np.sin(yaw), np.cos(yaw))
    half = np.abs(hx - hy)  # half-length of the shortened segment
    rad = np.minimum(hx, hy)
    box_caps = np.stack([cx - half * ux, cy - half * uy, cx + half * ux, cy + half * uy, rad], axis=1)
    cyl_caps = np.stack([c[:, 0], c[:, 1], c[:, 0], c[:, 1], c[:, 2]], axis=1)
    return np.concatenate([box_caps, cyl_caps], axis=0).reshape(-1, 5)
