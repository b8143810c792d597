"""PointNet encoder of the SAC-P baseline (paper Table I; Lobos-Tsunekawa et al. 2020)."""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from bevnav.perception.config import DictConfig, resolve_config
from bevnav.perception.pillar_kernels import segment_max_cpu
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

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        if points.dim() == 2:
            points = points.unsqueeze(0)
        valid = in_grid(points, self.config.grid)
        batch = torch.arange(points.shape[0], device=points.device).unsqueeze(1).expand_as(valid)
        x = self.mlp(points[valid])  # the MLP runs on the valid points only
        # max per cloud; starting from 0 is exact since x >= 0 (ReLU), and an empty cloud is 0
        if x.device.type == "cpu":  # the numba kernel: its backward ~15x faster than scatter_reduce's
            return segment_max_cpu(x, batch[valid], points.shape[0], empty=0.0)
        out = x.new_zeros((points.shape[0], self.out_dim))
        return out.scatter_reduce(0, batch[valid].unsqueeze(1).expand_as(x), x, "amax")

    def forward_traceable(self, points: torch.Tensor, backend: str | None = None) -> torch.Tensor:
        """``forward`` with static shapes, for ONNX export: the MLP on every point, invalid
        rows zeroed before the max (exact, the features are >= 0). ``backend`` is ignored."""
        if points.dim() == 2:
            points = points.unsqueeze(0)
        valid = in_grid(points, self.config.grid).unsqueeze(-1).to(points.dtype)
        return (self.mlp(points) * valid).amax(dim=1)
