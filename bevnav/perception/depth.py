"""Depth-image encoder of the DMCL baseline (Jiang et al. 2023; official_code.md).

3 stacked depth frames (100 x 100, depth / 5 m, NaN -> max), randomly cropped to 84 x 84 in
training; 4 conv layers of 32 filters (3 x 3, the first with stride 2), ReLU, flattened. The
learner's head (Linear 50, LayerNorm) goes on top, as in CURL/SAC-AE. Crops may be rectangular
(``image_size=(rows, columns)``): our camera's image is 80 x 60, and the learner keeps the same
84 % of each side as the official 84-of-100 crop (see :class:`bevnav.rl.sac.SACConfig`).
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from bevnav.perception.config import DictConfig, resolve_config


@dataclasses.dataclass(frozen=True)
class DepthConfig(DictConfig):
    """``frames`` stacked depth images of ``image_size`` pixels (a side, or ``(rows, columns)``);
    ``layers`` 3 x 3 convs of ``channels`` filters, the first with stride 2; depth is divided by
    ``max_depth``."""

    frames: int = 3
    image_size: int | tuple[int, int] = 84
    channels: int = 32
    layers: int = 4
    max_depth: float = 5.0


PRESETS: dict[str, DepthConfig] = {
    "paper": DepthConfig(),
    "cpu": DepthConfig(channels=16),
}


def normalize_depth(depth: torch.Tensor, max_depth: float = 5.0) -> torch.Tensor:
    """Depth in metres -> [0, 1]: NaN and inf (no return) become the maximum, then / max."""
    depth = torch.nan_to_num(depth, nan=max_depth, posinf=max_depth, neginf=0.0)
    return depth.clamp_(0.0, max_depth).div_(max_depth)  # in place on nan_to_num's new tensor


def crop_hw(size: int | tuple[int, int] | list[int]) -> tuple[int, int]:
    """``(rows, columns)`` of a crop given as a side or as ``(rows, columns)``."""
    return (int(size), int(size)) if isinstance(size, int) else (int(size[0]), int(size[1]))


def random_crop(images: torch.Tensor, size, generator: torch.Generator | None = None):
    """Crop each ``(B, C, H, W)`` image stack at its own uniform offset to ``size`` (a side or
    ``(rows, columns)``; DrQ)."""
    h, w = crop_hw(size)
    B, C, H, W = images.shape
    top = torch.randint(0, H - h + 1, (B,), generator=generator, device=images.device)
    left = torch.randint(0, W - w + 1, (B,), generator=generator, device=images.device)
    # every h x w window as a view (no copy), then one window per stack: 3.6x faster on CPU
    # than gathering the crops' pixels by index
    windows = images.unfold(2, h, 1).unfold(3, w, 1)  # (B, C, H - h + 1, W - w + 1, h, w)
    return windows[torch.arange(B, device=images.device), :, top, left]


def center_crop(images: torch.Tensor, size) -> torch.Tensor:
    """The evaluation counterpart of :func:`random_crop`."""
    h, w = crop_hw(size)
    H, W = images.shape[-2:]
    top, left = (H - h) // 2, (W - w) // 2
    return images[..., top:top + h, left:left + w]


class DepthCNN(nn.Module):
    """Normalised depth stack ``(B, frames, rows, columns)`` in [0, 1] -> ``(B, out_dim)`` flat
    conv features (use :func:`normalize_depth` on metres first)."""

    def __init__(self, preset: str = "paper", config=None, **overrides):
        super().__init__()
        self.config = cfg = resolve_config(PRESETS, preset, config, overrides)
        convs, c = [], cfg.frames
        for i in range(cfg.layers):
            convs += [nn.Conv2d(c, cfg.channels, 3, stride=2 if i == 0 else 1), nn.ReLU()]
            c = cfg.channels
        # channels-last (NHWC) weights and activations: oneDNN's convolutions on CPU run about 1.3x
        # faster forward + backward in this layout (benchmarks/results/learner_depth_nhwc.json);
        # the same numbers, and state dicts load either way
        self.convs = nn.Sequential(*convs).to(memory_format=torch.channels_last)
        rows, columns = ((n - 3) // 2 + 1 - 2 * (cfg.layers - 1) for n in crop_hw(cfg.image_size))
        self.out_dim = cfg.channels * rows * columns

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.dim() == 3:
            images = images.unsqueeze(0)
        return self.convs(images.contiguous(memory_format=torch.channels_last)).flatten(1)
