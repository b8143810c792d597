"""Point-cloud perception: the Sparse-Dense BEV network (paper section III-B) and the
encoders of the baselines. Every encoder maps its observation to ``(B, out_dim)`` features.

>>> from bevnav.perception import SparseDenseBEV, make_encoder
>>> enc = SparseDenseBEV(preset="cpu")          # (B, N, 3) base_link cloud -> (B, enc.out_dim)
"""

from __future__ import annotations

from torch import nn

from bevnav.perception.bev import PRESETS as BEV_PRESETS
from bevnav.perception.bev import BEVConfig, SparseDenseBEV
from bevnav.perception.depth import PRESETS as DEPTH_PRESETS
from bevnav.perception.depth import DepthCNN, DepthConfig, center_crop, normalize_depth, random_crop
from bevnav.perception.pillars import PillarFeatureNet, Pillars
from bevnav.perception.pointcloud import BEVGrid, crop, in_grid, pad_cloud, pillar_index, random_shift
from bevnav.perception.pointnet import PRESETS as POINTNET_PRESETS
from bevnav.perception.pointnet import PointNetConfig, PointNetEncoder
from bevnav.perception.sparse import BACKENDS, resolve_backend, spconv_available

#: encoder name -> (class, presets). "bev": BEVNav, SAC-B, CURL-B; "pointnet": SAC-P;
#: "depth": DMCL.
ENCODERS = {
    "bev": (SparseDenseBEV, BEV_PRESETS),
    "pointnet": (PointNetEncoder, POINTNET_PRESETS),
    "depth": (DepthCNN, DEPTH_PRESETS),
}


def make_encoder(name: str, preset: str = "paper", **kwargs) -> nn.Module:
    """Build encoder ``name`` (``bev``, ``pointnet``, ``depth``) at ``preset``;
    ``kwargs`` go to its constructor (``backend=``, ``config=``, or config fields)."""
    if name not in ENCODERS:
        raise ValueError(f"unknown encoder {name!r} (choose from {', '.join(ENCODERS)})")
    return ENCODERS[name][0](preset=preset, **kwargs)


__all__ = [
    "BACKENDS", "BEVConfig", "BEVGrid", "BEV_PRESETS", "DEPTH_PRESETS", "DepthCNN", "DepthConfig",
    "ENCODERS", "POINTNET_PRESETS", "PillarFeatureNet", "Pillars", "PointNetConfig",
    "PointNetEncoder", "SparseDenseBEV",
    "center_crop", "crop", "in_grid", "make_encoder", "normalize_depth", "pad_cloud",
    "pillar_index", "random_crop", "random_shift", "resolve_backend", "spconv_available",
]
