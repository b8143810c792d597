"""PointPillars-style pillar encoding (Lang et al. 2019), paper section III-B.

A cloud becomes a set of active pillars: every point is binned into its vertical pillar,
decorated with 8 features, passed through a shared Linear-LayerNorm-ReLU, and max-pooled over
the points of its pillar (no cap on points per pillar and no pillar sampling, unlike
PointPillars' fixed (P, N) tensor). Only active pillars are stored, so the pooling and its
backward cost O(points), not O(canvas). On CPU the decoration and the max run as numba kernels
(:mod:`bevnav.perception.pillar_kernels`, 5-17x faster than the torch ops), and with autograd
only the points that hold a pillar's max go through it (:meth:`PillarFeatureNet._max_points`);
on other devices as torch ops (``scatter_reduce``); both give the same pillars and features.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from bevnav.perception.pillar_kernels import decorate_cpu, segment_argmax_rows, segment_max_cpu
from bevnav.perception.pointcloud import BEVGrid, pillar_index

#: per-point features: x, y, z; offsets to the pillar's mean (3); offsets to its centre (x, y).
#: A pillar spans the whole z range, so a z offset to its centre would repeat z.
POINT_FEATURES = 8


@dataclasses.dataclass
class Pillars:
    """The active pillars of a batch: ``features (M, C)`` at ``coords (M, 3)`` = (b, ix, iy),
    sorted by flat index ``(b * H + ix) * W + iy`` (so also by batch)."""

    features: torch.Tensor
    coords: torch.Tensor
    batch_size: int
    shape: tuple[int, int]

    def dense(self):
        """Canvas ``(B, C, H, W)`` (``channels_last`` memory, zero off the active pillars) and
        active mask ``(B, 1, H, W)`` float."""
        B, (H, W), C = self.batch_size, self.shape, self.features.shape[1]
        flat = (self.coords[:, 0] * H + self.coords[:, 1]) * W + self.coords[:, 2]
        canvas = self.features.new_zeros((B * H * W, C)).index_copy(0, flat, self.features)
        canvas = canvas.view(B, H, W, C).permute(0, 3, 1, 2)
        mask = self.features.new_zeros(B * H * W).index_fill(0, flat, 1.0).view(B, 1, H, W)
        return canvas, mask


def decorate(points: torch.Tensor, grid: BEVGrid):
    """Decorate the in-grid points of a ``(B, N, 3)`` cloud.

    Returns ``features (P, 8)`` of the P valid points (all clouds together, in point order),
    each point's slot ``(P,)`` among the M active pillars (numbered in flat order), and the
    active pillars' ``coords (M, 3)``. CPU clouds go through the numba kernel.
    """
    if points.device.type == "cpu":
        return decorate_cpu(points, grid)
    return decorate_torch(points, grid)


def decorate_torch(points: torch.Tensor, grid: BEVGrid):
    """:func:`decorate` in torch ops (any device; the reference for the CPU kernel)."""
    B = points.shape[0]
    H, W = grid.shape
    ix, iy, valid = pillar_index(points, grid)
    b = torch.arange(B, device=points.device).unsqueeze(1).expand_as(ix)
    flat = ((b * H + ix) * W + iy)[valid]
    p = points[valid]

    # active pillars in flat order and each point's slot among them (no sort needed)
    active = torch.zeros(B * H * W, dtype=torch.bool, device=points.device)
    active[flat] = True
    active_flat = active.nonzero().squeeze(1)
    slot = (active.cumsum(0) - 1)[flat]
    M = active_flat.shape[0]

    count = p.new_zeros(M).index_add_(0, slot, torch.ones_like(p[:, 0]))
    mean = p.new_zeros((M, 3)).index_add_(0, slot, p) / count.unsqueeze(1)
    coords = torch.stack([active_flat // (H * W), (active_flat // W) % H, active_flat % W], dim=1)
    centre = torch.stack([grid.x_range[0] + (coords[:, 1].to(p.dtype) + 0.5) * grid.cell,
                          grid.y_range[0] + (coords[:, 2].to(p.dtype) + 0.5) * grid.cell], dim=1)
    features = torch.cat([p, p - mean[slot], p[:, :2] - centre[slot]], dim=1)
    return features, slot, coords


class PillarFeatureNet(nn.Module):
    """Points ``(B, N, 3)`` -> :class:`Pillars` with ``channels`` features per active pillar."""

    def __init__(self, grid: BEVGrid, channels: int = 32):
        super().__init__()
        self.grid = grid
        self.channels = channels
        # Linear (no bias: the norm has one), per-point LayerNorm (batch-size independent), ReLU.
        self.linear = nn.Linear(POINT_FEATURES, channels, bias=False)
        self.norm = nn.LayerNorm(channels)
        #: on CPU with autograd, run the point MLP with autograd on the points that hold a max
        #: only (:meth:`_max_points`; the same output and gradients); False: on every point
        self.grad_max_points_only = True
        #: without autograd, run the point MLP as :func:`_linear_norm_relu_nograd` (the same
        #: features, fewer passes); False: through the modules (the reference)
        self.fold_norm_without_grad = True

    def point_features(self, features: torch.Tensor) -> torch.Tensor:
        """The shared per-point MLP: decorated points ``(P, 8)`` -> ``(P, channels)`` (>= 0).

        Without autograd (the max-point search, target-encoder and acting passes) the same
        function runs as :func:`_linear_norm_relu_nograd`; with autograd (or when traced for
        export) as the modules."""
        if torch.is_grad_enabled() or torch.jit.is_tracing() or not self.fold_norm_without_grad:
            return torch.relu(self.norm(self.linear(features)))
        return _linear_norm_relu_nograd(features, self.linear.weight, self.norm)

    def forward(self, points: torch.Tensor) -> Pillars:
        if points.dim() == 2:
            points = points.unsqueeze(0)
        features, slot, coords = decorate(points, self.grid)
        M = coords.shape[0]
        # max over each pillar's points (every slot has at least one point)
        if features.device.type == "cpu":
            if torch.is_grad_enabled() and self.grad_max_points_only:
                features, slot = self._max_points(features, slot, M)
            pooled = segment_max_cpu(self.point_features(features), slot, M)
        else:
            x = self.point_features(features)
            pooled = x.new_zeros((M, self.channels)).scatter_reduce(
                0, slot.unsqueeze(1).expand_as(x), x, "amax", include_self=False)
        return Pillars(pooled, coords, points.shape[0], self.grid.shape)

    def _max_points(self, features: torch.Tensor, slot: torch.Tensor, num_pillars: int):
        """The points that hold some channel's max of their pillar, found without autograd.

        The max's gradient reaches only these points (about a quarter of a batch's: 17k of 65k
        in 4.4k pillars of 64 Square-World clouds), and the MLP treats each point on its own
        (Linear, LayerNorm over channels, ReLU), so running it with autograd on them alone gives
        the same pooled features and gradients (to float rounding) for a fraction of the
        backward (PointNet's trick, :meth:`bevnav.perception.pointnet.PointNetEncoder._max_points`).
        Every pillar keeps its points that hold a max, so none is left empty; the rows keep their
        order, so ties go to the same (first) point."""
        with torch.no_grad():
            rows = segment_argmax_rows(self.point_features(features), slot, num_pillars)
        return features[rows], slot[rows]


def _linear_norm_relu_nograd(x: torch.Tensor, weight: torch.Tensor, norm: nn.LayerNorm) -> torch.Tensor:
    """``relu(norm(x @ weight.T))`` without autograd, in fewer passes over the ``(P, C)`` output.

    LayerNorm's mean over the output channels is linear in ``x``, so it is folded into the
    weights (``weight`` minus its mean row gives centred outputs straight from the GEMM); the
    variance is one matrix-vector product of the squares; scale, shift and ReLU run in place.
    Why not ``nn.LayerNorm``: over the cpu preset's 16 channels its CPU kernel is dominated by
    per-row overhead (about 4 ms for a 64-cloud batch's 65k points, 5x the Linear's); this path
    cuts a BEV method's update by 4-14 % (docs/learner_bench.md, "The pillar net without
    autograd"). Equal to the modules' output to float rounding (centring before, not after, the
    float32 sums).
    """
    y = x @ (weight - weight.mean(0, keepdim=True)).T  # (P, C), each row's mean already 0
    C = y.shape[1]
    var = torch.mm(y * y, y.new_full((C, 1), 1.0 / C))  # (P, 1), biased, as LayerNorm's
    y.mul_(var.add_(norm.eps).rsqrt_())
    if norm.weight is not None:
        y.mul_(norm.weight)
    if norm.bias is not None:
        y.add_(norm.bias)
    return y.relu_()


def dense_pillar_canvas(pfn: PillarFeatureNet, points: torch.Tensor):
    """``pfn(points).dense()`` with static shapes: canvas ``(B, C, H, W)`` and mask ``(B, 1, H, W)``.

    The same numbers as :func:`decorate` + pooling + :meth:`Pillars.dense` (to float rounding
    of the per-pillar means), computed without selecting the valid points or the active pillars:
    every point keeps its row, and points outside the grid go to one extra trash slot of the
    canvas. No op depends on how many points or pillars are valid, so the graph traces to ONNX
    (``bevnav export``); the max pool over a pillar's points starts from 0, which is exact
    because the pooled features are ReLU outputs (>= 0). Slower than the sparse path when
    training (a full canvas per cloud), so only deployment uses it.
    """
    if points.dim() == 2:
        points = points.unsqueeze(0)
    grid, C = pfn.grid, pfn.channels
    B = points.shape[0]
    H, W = grid.shape
    ix, iy, valid = pillar_index(points, grid)
    b = torch.arange(B, device=points.device).unsqueeze(1).expand_as(ix)
    trash = B * H * W
    flat = torch.where(valid, (b * H + ix) * W + iy, torch.full_like(ix, trash)).reshape(-1)
    p = points.reshape(-1, 3)
    vf = valid.reshape(-1, 1).to(p.dtype)
    count = p.new_zeros(trash + 1).scatter_add(0, flat, vf[:, 0])
    total = p.new_zeros((trash + 1, 3)).scatter_add(0, flat.unsqueeze(1).expand(-1, 3), p * vf)
    mean = total / count.clamp(min=1.0).unsqueeze(1)
    centre = torch.stack([grid.x_range[0] + (ix.reshape(-1).to(p.dtype) + 0.5) * grid.cell,
                          grid.y_range[0] + (iy.reshape(-1).to(p.dtype) + 0.5) * grid.cell], dim=1)
    features = torch.cat([p, p - mean[flat], p[:, :2] - centre], dim=1)
    x = pfn.point_features(features) * vf
    pooled = p.new_zeros((trash + 1, C)).scatter_reduce(0, flat.unsqueeze(1).expand(-1, C), x, "amax")
    canvas = pooled[:trash].view(B, H, W, C).permute(0, 3, 1, 2)
    mask = (count[:trash] > 0).to(p.dtype).view(B, 1, H, W)
    return canvas, mask
