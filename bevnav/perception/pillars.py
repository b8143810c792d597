"""PointPillars-style pillar encoding (Lang et al. 2019), paper section III-B.

A cloud becomes a BEV canvas: every point is binned into its vertical pillar, decorated
with 8 features, passed through a shared Linear-LayerNorm-ReLU, and max-pooled over the
points of its pillar (``torch.scatter_reduce``, no cap on points per pillar and no pillar
sampling, unlike PointPillars' fixed (P, N) tensor). Empty pillars are zero and inactive.
"""

from __future__ import annotations

import torch
from torch import nn

from bevnav.perception.pointcloud import BEVGrid, pillar_index

#: per-point features: x, y, z; offsets to the pillar's mean (3); offsets to its centre (x, y).
#: A pillar spans the whole z range, so a z offset to its centre would repeat z.
POINT_FEATURES = 8


def decorate(points: torch.Tensor, grid: BEVGrid):
    """Decorate the in-grid points of a ``(B, N, 3)`` cloud.

    Returns ``features (P, 8)`` for the P valid points (all clouds together), their flat
    pillar index ``(P,)`` into ``B * H * W`` (``(b * H + ix) * W + iy``) and the point count of
    every pillar ``(B * H * W,)``.
    """
    B = points.shape[0]
    H, W = grid.shape
    ix, iy, valid = pillar_index(points, grid)
    b = torch.arange(B, device=points.device).unsqueeze(1).expand_as(ix)
    flat = ((b * H + ix) * W + iy)[valid]
    p = points[valid]
    ix, iy = ix[valid], iy[valid]

    n = B * H * W
    count = torch.zeros(n, device=points.device, dtype=p.dtype).index_add_(
        0, flat, torch.ones_like(p[:, 0]))
    total = torch.zeros((n, 3), device=points.device, dtype=p.dtype).index_add_(0, flat, p)
    mean = total[flat] / count[flat].unsqueeze(1)
    centre = torch.stack([grid.x_range[0] + (ix.to(p.dtype) + 0.5) * grid.cell,
                          grid.y_range[0] + (iy.to(p.dtype) + 0.5) * grid.cell], dim=1)
    features = torch.cat([p, p - mean, p[:, :2] - centre], dim=1)
    return features, flat, count


class PillarFeatureNet(nn.Module):
    """Points -> BEV canvas ``(B, C, H, W)`` and active-pillar mask ``(B, 1, H, W)``.

    The canvas is in ``channels_last`` memory format (what the masked dense convolutions
    want); features of inactive pillars are exactly zero.
    """

    def __init__(self, grid: BEVGrid, channels: int = 32):
        super().__init__()
        self.grid = grid
        self.channels = channels
        # Linear (no bias: the norm has one), per-point LayerNorm (batch-size independent), ReLU.
        self.linear = nn.Linear(POINT_FEATURES, channels, bias=False)
        self.norm = nn.LayerNorm(channels)

    def forward(self, points: torch.Tensor):
        if points.dim() == 2:
            points = points.unsqueeze(0)
        B = points.shape[0]
        H, W = self.grid.shape
        features, flat, count = decorate(points, self.grid)
        x = torch.relu(self.norm(self.linear(features)))
        canvas = x.new_zeros((B * H * W, self.channels))
        # max over each pillar's points; pillars without points keep their zero.
        canvas = canvas.scatter_reduce(0, flat.unsqueeze(1).expand_as(x), x, "amax",
                                       include_self=False)
        canvas = canvas.view(B, H, W, self.channels).permute(0, 3, 1, 2)  # NCHW, channels_last
        mask = (count > 0).to(x.dtype).view(B, 1, H, W)
        return canvas, mask
