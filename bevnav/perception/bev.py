"""The Sparse-Dense BEV network (paper section III-B, sizes from III-F).

points -> pillars (PointPillars) -> sparse 2D blocks while the grid is sparse -> dense 2D
blocks once downsampling has filled it in -> global max pool -> latent ``s_t`` (eq. 2).
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from bevnav.perception.config import DictConfig, resolve_config
from bevnav.perception.pillars import PillarFeatureNet, dense_pillar_canvas
from bevnav.perception.pointcloud import BEVGrid
from bevnav.perception.sparse import (SparseLayer, SparseStage, channel_post, dense_forward, resolve_backend,
                                      rulebook_forward)


POOLS = ("max", "flatten")  # BEVConfig.pool


@dataclasses.dataclass(frozen=True)
class BEVConfig(DictConfig):
    """Sizes of a :class:`SparseDenseBEV`.

    ``sparse_channels``: one block each; block 1 at full resolution (SubM), every later one
    opens with a stride-2 sparse conv. ``subm_per_block`` SubM convs follow in each block.
    ``dense_channels``: one 3 x 3 dense conv block each, at the last sparse resolution.
    ``norm``: ``"layer"`` (per-site LayerNorm over channels) or ``"none"``.
    ``pool``: how ``f_bev`` becomes the latent: ``"max"`` (the paper's global max pool, eq. 2;
    ``C`` features that do not say where in the grid a feature fired) or ``"flatten"`` (all
    ``C x H' x W'`` values, as the CURL / SAC-AE pixel encoders do, so the head sees where
    obstacles are; a departure from the paper, see docs/perception.md "Pooling").
    """

    grid: BEVGrid = BEVGrid()
    pfn_channels: int = 32
    sparse_channels: tuple[int, ...] = (16, 32, 64, 128)
    subm_per_block: int = 1
    dense_channels: tuple[int, ...] = (128, 128, 128)
    norm: str = "layer"
    pool: str = "max"

    def __post_init__(self):
        if self.pool not in POOLS:
            raise ValueError(f"BEVConfig.pool: must be one of {', '.join(POOLS)}, got {self.pool!r}")


#: ``paper``: section III-F's sizes. ``cpu``: the same shape (pillars, 4 sparse blocks from full
#: resolution, dense blocks, max pool, same grid range) at about a tenth of the compute, so
#: a SAC update at batch 64 fits 100 ms on 2 cores (see docs/perception.md for the figures).
PRESETS: dict[str, BEVConfig] = {
    "paper": BEVConfig(),
    "cpu": BEVConfig(pfn_channels=16, sparse_channels=(8, 16, 32, 32), subm_per_block=0,
                     dense_channels=(64,)),
}


def bev_sparse_channels(preset: str, blocks: int) -> tuple[int, ...]:
    """The first ``blocks`` sparse blocks of ``preset`` (:data:`PRESETS`): the encoder's last
    stage then works on cells ``2 ** (blocks - 1)`` pillars wide (``BEVConfig.sparse_channels``;
    ``SACConfig.bev_blocks``). A one-line ``ValueError`` outside 1 to the preset's count."""
    channels = PRESETS[preset].sparse_channels
    if not 1 <= blocks <= len(channels):
        raise ValueError(f"bev_blocks: the {preset} preset has 1 to {len(channels)} sparse blocks, got {blocks}")
    return tuple(channels[:blocks])


class SparseDenseBEV(nn.Module):
    """Point cloud ``(B, N, 3)`` (or ``(N, 3)``) in base_link -> latent ``(B, out_dim)``.

    Args:
        preset: ``"paper"`` or ``"cpu"`` (:data:`PRESETS`).
        backend: ``"auto"`` (spconv on CUDA when installed, else dense; rulebook on CPU), ``"dense"``,
            ``"rulebook"`` or ``"spconv"``; all give the same numbers with the same weights,
            and the state dict is the same, so weights move between backends.
        config: a :class:`BEVConfig` (or its dict) instead of the preset.
        **overrides: fields of the config to replace, e.g. ``grid=BEVGrid(cell=0.3)``.

    Points outside ``config.grid`` (the ``(0, 0, 0)`` padding included) are ignored.
    ``forward(points, return_bev=True)`` also returns the BEV map ``f_bev (B, C, H', W')``.
    """

    def __init__(self, preset: str = "paper", backend: str = "auto", config=None, **overrides):
        super().__init__()
        self.config = resolve_config(PRESETS, preset, config, overrides)
        resolve_backend(backend, torch.device("cpu"))  # validate the name now
        self.backend = backend
        cfg = self.config
        self.grid = cfg.grid
        self.pillars = PillarFeatureNet(cfg.grid, cfg.pfn_channels)
        self.sparse = SparseStage(cfg.pfn_channels, tuple(cfg.sparse_channels),
                                  cfg.subm_per_block, cfg.norm)
        dense, c = [], self.sparse.out_channels
        for c_out in cfg.dense_channels:
            dense.append(SparseLayer(c, c_out, stride=1, norm=cfg.norm))  # used densely
            c = c_out
        self.dense = nn.ModuleList(dense)
        self.bev_shape = self.sparse.output_shape(cfg.grid.shape)
        self.out_dim = c if cfg.pool == "max" else c * self.bev_shape[0] * self.bev_shape[1]

    def forward(self, points: torch.Tensor, backend: str | None = None, return_bev: bool = False):
        if points.dim() == 2:
            points = points.unsqueeze(0)
        backend = resolve_backend(backend or self.backend, points.device)
        x = self._dense_blocks(self.sparse(self.pillars(points), backend))
        s = self._pool(x)
        return (s, x) if return_bev else s

    def _pool(self, x: torch.Tensor) -> torch.Tensor:
        """``f_bev (B, C, H', W')`` -> ``(B, out_dim)``: ``s_t = Pool(f_bev)``, eq. 2."""
        if self.config.pool == "max":
            return x.amax(dim=(2, 3))
        return x.flatten(1)  # channels_last memory, but flatten follows the logical (C, H', W') order

    def _dense_blocks(self, x: torch.Tensor) -> torch.Tensor:
        """The dense blocks on the sparse stage's (densified) output: ``f_bev``."""
        x = x.contiguous(memory_format=torch.channels_last)
        for layer in self.dense:
            x = channel_post(layer, layer.conv(x))
        return x

    def forward_traceable(self, points: torch.Tensor, backend: str = "rulebook") -> torch.Tensor:
        """``forward`` in ops that trace to ONNX (``bevnav export``); the same latent as every
        backend (tested to 1e-5). The pillar scatter is
        :func:`~bevnav.perception.pillars.dense_pillar_canvas` (static shapes); the sparse
        layers run as ``rulebook`` (gather-GEMM over the active sites; their number is
        data-dependent, which ONNX carries through NonZero) or ``dense`` (masked dense convs,
        static shapes, slower at our ~1 % occupancy). The batch size is traced as a constant.
        """
        if points.dim() == 2:
            points = points.unsqueeze(0)
        canvas, mask = dense_pillar_canvas(self.pillars, points)
        if backend == "dense":
            x = dense_forward(self.sparse.layers, canvas, mask)
        elif backend == "rulebook":
            B = points.shape[0]
            coords = mask[:, 0].nonzero()
            f = canvas.permute(0, 2, 3, 1)[coords[:, 0], coords[:, 1], coords[:, 2]]
            # one extra cloud (batch index B) with one zero site, so the site list is never
            # empty (onnxruntime cannot reshape 0 rows); it has no neighbour in the real
            # clouds (the rulebook is per cloud) and its output is dropped
            coords = torch.cat([coords, torch.tensor([[B, 0, 0]], dtype=coords.dtype, device=coords.device)])
            f = torch.cat([f, f.new_zeros((1, f.shape[1]))])
            x = rulebook_forward(self.sparse.layers, f, coords, B + 1, self.grid.shape, traceable=True)[:B]
        else:
            raise ValueError(f"forward_traceable: backend must be 'rulebook' or 'dense', got {backend!r}")
        return self._pool(self._dense_blocks(x))
