"""PointNet encoder of the SAC-P baseline (paper Table I; Lobos-Tsunekawa et al. 2020)."""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from bevnav.perception.config import DictConfig, resolve_config
from bevnav.perception.pillar_kernels import segment_argmax_rows, segment_max_cpu
from bevnav.perception.pointcloud import BEVGrid, in_grid


@dataclasses.dataclass(frozen=True)
class PointNetConfig(DictConfig):
    """Shared per-point MLP widths (each Linear -> LayerNorm -> ReLU), then a max pool.
    Points outside ``grid`` (the padding included) are left out, as for the BEV encoder."""

    grid: BEVGrid = BEVGrid()
    channels: tuple[int, ...] = (64, 128, 256)


PRESETS: dict[str, PointNetConfig] = {
    "paper": PointNetConfig(),
    "cpu": PointNetConfig(channels=(32, 64, 128)),
}


class PointNetEncoder(nn.Module):
    """Point cloud ``(B, N, 3)`` -> ``(B, out_dim)``: shared MLP, max over the valid points.

    Invariant to point order; a cloud with no valid point maps to zeros (the features are
    ReLU outputs, >= 0, so the masked max starts from 0).
    """

    def __init__(self, preset: str = "paper", config=None, **overrides):
        super().__init__()
        self.config = resolve_config(PRESETS, preset, config, overrides)
        layers, c = [], 3
        for c_out in self.config.channels:
            layers += [nn.Linear(c, c_out), nn.LayerNorm(c_out), nn.ReLU()]
            c = c_out
        self.mlp = nn.Sequential(*layers)
        self.out_dim = c
        #: on CPU with autograd, run the MLP with autograd on the points that hold a max only
        #: (:meth:`_max_points`; the same output and gradients); False: on every point (the reference)
        self.grad_max_points_only = True

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        if points.dim() == 2:
            points = points.unsqueeze(0)
        valid = in_grid(points, self.config.grid)
        batch = torch.arange(points.shape[0], device=points.device).unsqueeze(1).expand_as(valid)
        p, cloud = points[valid], batch[valid]  # the MLP runs on the valid points only
        # max per cloud; starting from 0 is exact since x >= 0 (ReLU), and an empty cloud is 0
        if p.device.type == "cpu":  # the numba kernel: its backward ~15x faster than scatter_reduce's
            if torch.is_grad_enabled() and self.grad_max_points_only:
                p, cloud = self._max_points(p, cloud, points.shape[0])
            return segment_max_cpu(self.mlp(p), cloud, points.shape[0], empty=0.0)
        x = self.mlp(p)
        out = x.new_zeros((points.shape[0], self.out_dim))
        return out.scatter_reduce(0, cloud.unsqueeze(1).expand_as(x), x, "amax")

    def _max_points(self, p: torch.Tensor, cloud: torch.Tensor, num_clouds: int):
        """The points that hold some channel's max of their cloud, found without autograd.

        The max's gradient reaches only these points (at most ``out_dim`` per cloud, of ~1024),
        and the MLP treats each point on its own (Linear, LayerNorm over channels, ReLU), so
        running it with autograd on these alone gives the same output and the same gradients
        (to float rounding) for a fraction of the backward: a sac-p update at batch 64 takes
        0.61x (cpu preset) / 0.56x (paper) the time of autograd on every point
        (benchmarks/results/learner_pointnet_grad.json, docs/learner_bench.md)."""
        with torch.no_grad():
            rows = segment_argmax_rows(self.mlp(p), cloud, num_clouds, empty=0.0)
        return p[rows], cloud[rows]

    def forward_traceable(self, points: torch.Tensor, backend: str | None = None) -> torch.Tensor:
        """``forward`` with static shapes, for ONNX export: the MLP on every point, invalid
        rows zeroed before the max (exact, the features are >= 0). ``backend`` is ignored."""
        if points.dim() == 2:
            points = points.unsqueeze(0)
        valid = in_grid(points, self.config.grid).unsqueeze(-1).to(points.dtype)
        return (self.mlp(points) * valid).amax(dim=1)
