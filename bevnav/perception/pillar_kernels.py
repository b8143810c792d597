"""CPU kernels (numba) for the pillar stage: point decoration and the max over each pillar.

Why our own kernels: on CPU the pillar stage was half of a BEV method's SAC update (cpu preset,
batch 64 x 1024 points; docs/learner_bench.md, "The encoder's CPU kernels"). Its torch ops each sweep the
whole ``(P, C)`` point-feature tensor or the ``B x H x W`` canvas: the decoration took 8.8 ms
(a cumulative sum over the 524k-cell canvas to number the pillars, float64 binning, gathers of
the per-pillar means), and ``scatter_reduce("amax")``'s backward 13 ms (it compares every point
with its pillar's max to split the gradient among ties). One pass over the points does each
job here. PyTorch has no segment-max with argmax on CPU (``torch.segment_reduce`` needs sorted
points and its backward still sweeps ``(P, C)``); torch-scatter is not a dependency.

The results are those of the torch path (:func:`bevnav.perception.pillars.decorate_torch` and
``scatter_reduce``): the same binning (float64, half-open cells, bounds rounded to the points'
dtype), the same pillar numbering (flat order ``(b * H + ix) * W + iy``), the same sums in the
same point order, the same pillar centres: the same features, bit for bit. The one difference:
where several points of a pillar tie for a channel's max, the gradient goes to the first of
them instead of being split among them (both are subgradients of the max; ties of ReLU outputs
are zeros, whose gradient the ReLU stops anyway).
"""

from __future__ import annotations

import numpy as np
import torch
from bevnav.jit import njit


@njit(cache=True)
def _decorate(points, x0, y0, z0, z1, cell, nx, ny, centre_x, centre_y):
    """points ``(B, N, 3)`` -> features ``(P, 8)``, slot ``(P,)``, coords ``(M, 3)`` (int64).

    ``x0, y0, z0, z1``: the grid's bounds in the points' dtype (binning); ``centre_x (nx,)``,
    ``centre_y (ny,)``: the pillar centres along each axis, in the points' dtype."""
    B, N = points.shape[0], points.shape[1]
    flat = np.full(B * N, -1, np.int64)
    slot_of = np.full(B * nx * ny, -1, np.int64)
    for b in range(B):
        for n in range(N):
            px, py, pz = np.float64(points[b, n, 0]), np.float64(points[b, n, 1]), np.float64(points[b, n, 2])
            fx = np.floor((px - x0) / cell)
            fy = np.floor((py - y0) / cell)
            if fx >= 0 and fx < nx and fy >= 0 and fy < ny and pz >= z0 and pz <= z1:
                f = (b * nx + np.int64(fx)) * ny + np.int64(fy)
                flat[b * N + n] = f
                slot_of[f] = 0
    # number the active pillars in flat order (so also by batch)
    M = 0
    for f in range(B * nx * ny):
        if slot_of[f] == 0:
            slot_of[f] = M + 1  # 1-based while counting; 0 marks "active, not yet numbered"
            M += 1
    coords = np.empty((M, 3), np.int64)
    for f in range(B * nx * ny):
        s = slot_of[f] - 1
        if s >= 0:
            coords[s, 0] = f // (nx * ny)
            coords[s, 1] = (f // ny) % nx
            coords[s, 2] = f % ny
    P = 0
    for i in range(B * N):
        if flat[i] >= 0:
            P += 1
    slot = np.empty(P, np.int64)
    count = np.zeros(M, points.dtype)
    total = np.zeros((M, 3), points.dtype)
    features = np.empty((P, 8), points.dtype)
    j = 0
    for i in range(B * N):
        if flat[i] >= 0:
            s = slot_of[flat[i]] - 1
            slot[j] = s
            count[s] += 1
            for d in range(3):
                v = points[i // N, i % N, d]
                features[j, d] = v
                total[s, d] += v  # in point order, as torch's index_add_
            j += 1
    for j in range(P):
        s = slot[j]
        for d in range(3):
            features[j, 3 + d] = features[j, d] - total[s, d] / count[s]
        features[j, 6] = features[j, 0] - centre_x[coords[s, 1]]
        features[j, 7] = features[j, 1] - centre_y[coords[s, 2]]
    return features, slot, coords


@njit(cache=True)
def _segment_max(y, slot, M, start):
    """Max of each segment's rows of ``y (P, C)`` and the row that holds it (the first).

    ``start``: NaN, every segment has a row; a number, the max starts from it (``arg`` -1 where
    no row exceeds it, and that output gets no gradient)."""
    P, C = y.shape
    pooled = np.full((M, C), start, y.dtype)
    arg = np.full((M, C), -1, np.int64)
    for p in range(P):
        s = slot[p]
        for c in range(C):
            if y[p, c] > pooled[s, c] or (arg[s, c] < 0 and np.isnan(start)):
                pooled[s, c] = y[p, c]
                arg[s, c] = p
    return pooled, arg


@njit(cache=True)
def _segment_max_backward(grad, arg, P):
    M, C = grad.shape
    out = np.zeros((P, C), grad.dtype)
    for m in range(M):
        for c in range(C):
            if arg[m, c] >= 0:
                out[arg[m, c], c] = grad[m, c]
    return out


def decorate_cpu(points: torch.Tensor, grid):
    """:func:`bevnav.perception.pillars.decorate` for a CPU cloud ``(B, N, 3)``, in one pass."""
    dt = points.dtype
    bound = lambda v: float(torch.tensor(v, dtype=dt))  # as pillar_index: bounds in the points' dtype
    pts = np.ascontiguousarray(points.detach().numpy())
    # pillar centres with the torch path's own ops, so that the offsets to them match it bit for bit
    centre = lambda lo, n: (lo + (torch.arange(n).to(dt) + 0.5) * grid.cell).numpy()
    features, slot, coords = _decorate(pts, bound(grid.x_range[0]), bound(grid.y_range[0]),
                                       bound(grid.z_range[0]), bound(grid.z_range[1]),
                                       float(grid.cell), grid.nx, grid.ny,
                                       centre(grid.x_range[0], grid.nx), centre(grid.y_range[0], grid.ny))
    return torch.from_numpy(features), torch.from_numpy(slot), torch.from_numpy(coords)


def segment_argmax_rows(y: torch.Tensor, slot: torch.Tensor, num_segments: int,
                        empty: float | None = None) -> torch.Tensor:
    """The rows of ``y (P, C)`` that hold some segment's max in some channel (the rows
    :func:`segment_max_cpu`'s gradient can reach), sorted; ``empty`` as there."""
    _, arg = _segment_max(np.ascontiguousarray(y.detach().numpy()), slot.numpy(), num_segments,
                          float("nan") if empty is None else float(empty))
    return torch.from_numpy(np.flatnonzero(_held_rows(arg, y.shape[0])))


@njit(cache=True)
def _held_rows(arg, P):
    """Mask ``(P,)`` of the rows some ``arg`` entry names: a mark per entry, no sort (``np.unique``
    took 11 ms on 70k random entries, the size of a 64-cloud batch's, against 0.13 ms)."""
    held = np.zeros(P, np.bool_)
    M, C = arg.shape
    for m in range(M):
        for c in range(C):
            if arg[m, c] >= 0:
                held[arg[m, c]] = True
    return held


class SegmentMax(torch.autograd.Function):
    """``out[m, c] = max over points p of pillar m of y[p, c]``; the gradient flows to the argmax."""

    @staticmethod
    def forward(ctx, y: torch.Tensor, slot: torch.Tensor, num_segments: int, empty: float):
        pooled, arg = _segment_max(np.ascontiguousarray(y.detach().numpy()), slot.numpy(), num_segments, empty)
        ctx.save_for_backward(torch.from_numpy(arg))
        ctx.num_points = y.shape[0]
        return torch.from_numpy(pooled)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        (arg,) = ctx.saved_tensors
        out = _segment_max_backward(np.ascontiguousarray(grad.numpy()), arg.numpy(), ctx.num_points)
        return torch.from_numpy(out), None, None, None


def segment_max_cpu(y: torch.Tensor, slot: torch.Tensor, num_segments: int,
                    empty: float | None = None) -> torch.Tensor:
    """Per-segment max of CPU rows ``y (P, C)`` (``slot (P,)`` in ``[0, num_segments)``),
    differentiable in ``y``. ``empty=None``: every segment has a row (pillars); a number: the
    max starts from it (``scatter_reduce("amax", include_self=True)`` on a tensor of it, which
    PointNet uses with 0 so that a cloud without points gives zeros)."""
    return SegmentMax.apply(y, slot, num_segments, float("nan") if empty is None else float(empty))
