"""Sparse 2D convolution over a BEV canvas, three interchangeable backends.

A *submanifold* conv (SubM, Graham et al. 2018) computes outputs only at active sites, from
active inputs only; a *strided sparse* conv activates every output site whose window holds an
active input. Each layer here is conv (3 x 3, no bias) -> per-site LayerNorm -> ReLU, the
weights held once, in ``nn.Conv2d`` layout ``(C_out, C_in, 3, 3)``, whatever the backend:

* ``dense`` - masked dense PyTorch, any device. Inputs are exactly zero off the active set
  (so a dense conv reads active inputs only); after the layer the output is multiplied by the
  active mask, so norm bias and ReLU never leak into inactive sites. A strided layer's
  output mask is the max-pool of its input mask with the conv's kernel, stride and padding.
* ``rulebook`` - gather-GEMM over the active sites only: for each output site, the indices of
  its 9 input neighbours (a rulebook; a missing neighbour points at a zero row), gathered into
  ``(M, 9 * C_in)`` and multiplied by the weight as one matrix. Any device.
* ``spconv`` - spconv 2.x (``SubMConv2d`` / ``SparseConv2d``) fed with the same weights,
  permuted to its KRSC layout. Needs the ``spconv`` package; its CPU build runs forward only.

The norm is a LayerNorm over the channels of each site: it depends on nothing but the site's
own features, so it is the same op on a dense canvas and on a ``(M, C)`` feature list (the
backends agree to float rounding), it needs no batch statistics (batch 1 when acting and 64
in the update give the same features) and has no train/eval difference for target networks.
"""

from __future__ import annotations

import functools
import importlib.util

import torch
import torch.nn.functional as F
from torch import nn

from bevnav.perception.rulebook_kernels import rulebook_cpu

BACKENDS = ("auto", "dense", "rulebook", "spconv")


@functools.cache
def spconv_available() -> bool:
    """True when ``spconv.pytorch`` imports (checked once; the import takes seconds)."""
    if importlib.util.find_spec("spconv") is None:
        return False
    try:
        import spconv.pytorch  # noqa: F401
    except Exception:  # a broken build (missing cumm, CUDA mismatch) counts as absent
        return False
    return True


def resolve_backend(backend: str, device: torch.device) -> str:
    """``auto`` -> ``spconv`` on CUDA when spconv imports, ``dense`` on CUDA without it,
    ``rulebook`` on CPU (measured fastest there, at batch 1 and 64: docs/perception.md)."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown sparse backend {backend!r} (choose from {', '.join(BACKENDS)})")
    if backend != "auto":
        return backend
    if device.type == "cuda":
        return "spconv" if spconv_available() else "dense"
    return "rulebook"


class SparseLayer(nn.Module):
    """One sparse layer: 3 x 3 conv (SubM when ``stride == 1``, strided sparse otherwise),
    per-site LayerNorm (or none, then the conv has a bias), ReLU."""

    def __init__(self, c_in: int, c_out: int, stride: int = 1, norm: str = "layer"):
        super().__init__()
        if norm not in ("layer", "none"):
            raise ValueError(f"norm must be 'layer' or 'none', got {norm!r}")
        self.stride = stride
        self.conv = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=norm == "none")
        self.norm = nn.LayerNorm(c_out) if norm == "layer" else nn.Identity()

    @property
    def subm(self) -> bool:
        return self.stride == 1

    def post(self, f: torch.Tensor) -> torch.Tensor:
        """Norm and ReLU on site features ``(..., C)`` (channels last)."""
        return torch.relu(self.norm(f))


def channel_post(layer: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """``layer.post`` on an NCHW tensor, through a channels-last view (no copy when the
    tensor is in ``channels_last`` memory format, as every canvas here is)."""
    return layer.post(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


def out_shape(shape: tuple[int, int], stride: int) -> tuple[int, int]:
    """Spatial shape after a 3 x 3 conv with padding 1."""
    return tuple((n + 2 - 3) // stride + 1 for n in shape)


# --- dense-masked backend ---------------------------------------------------------------------

def dense_forward(layers, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Masked dense forward. ``x (B, C, H, W)`` is zero where ``mask (B, 1, H, W)`` is 0."""
    for layer in layers:
        if not layer.subm:
            mask = F.max_pool2d(mask, 3, layer.stride, 1)  # strided sparse conv: output sites
        x = channel_post(layer, layer.conv(x)) * mask  # outputs only at active sites
    return x


# --- rulebook (gather-GEMM) backend -----------------------------------------------------------

def _neighbours(coords: torch.Tensor, in_coords: torch.Tensor, shape, batch: int,
                stride: int) -> torch.Tensor:
    """Rulebook ``(M_out, 9)``: for output site ``coords[i]`` and kernel tap ``(kh, kw)``, the
    row in ``in_coords`` of input ``(stride * h - 1 + kh, stride * w - 1 + kw)``, or
    ``len(in_coords)`` (a zero row) when that input is inactive or off the canvas."""
    H, W = shape
    m_in = in_coords.shape[0]
    lookup = torch.full((batch, H + 2, W + 2), m_in, dtype=torch.long, device=coords.device)
    b, h, w = in_coords.unbind(1)
    lookup[b, h + 1, w + 1] = torch.arange(m_in, device=coords.device)
    b, h, w = coords.unbind(1)
    taps = torch.arange(3, device=coords.device)
    # padded-lookup position of tap k: stride * o - 1 + k + 1
    rows = (stride * h).unsqueeze(1) + taps  # (M, 3)
    cols = (stride * w).unsqueeze(1) + taps
    return lookup[b[:, None, None], rows[:, :, None], cols[:, None, :]].reshape(-1, 9)


def rulebook_conv(layer: SparseLayer, f: torch.Tensor, nbr: torch.Tensor) -> torch.Tensor:
    """Gather the 9 neighbours of every output site and apply the weight as one GEMM."""
    w = layer.conv.weight  # (C_out, C_in, kh, kw) -> (kh * kw * C_in, C_out), taps as in nbr
    w = w.permute(2, 3, 1, 0).reshape(-1, w.shape[0])
    padded = torch.cat([f, f.new_zeros((1, f.shape[1]))])
    # index_select: its backward is an index_add, much faster on CPU than indexing's index_put
    cols = padded.index_select(0, nbr.reshape(-1)).view(nbr.shape[0], -1)
    out = cols @ w
    if layer.conv.bias is not None:
        out = out + layer.conv.bias
    return layer.post(out)


def _mask(coords: torch.Tensor, batch: int, shape) -> torch.Tensor:
    H, W = shape
    flat = (coords[:, 0] * H + coords[:, 1]) * W + coords[:, 2]
    m = torch.zeros(batch * H * W, device=coords.device).index_fill(0, flat, 1.0)
    return m.view(batch, 1, H, W)


def rulebook_torch(in_coords: torch.Tensor, shape, batch: int, stride: int):
    """A layer's output sites ``(M', 3)`` and rulebook ``(M', 9)`` in torch ops (any device,
    traceable to ONNX): a strided layer's output sites are the max-pool of the input mask."""
    if stride == 1:
        return in_coords, _neighbours(in_coords, in_coords, shape, batch, 1)
    out_coords = F.max_pool2d(_mask(in_coords, batch, shape), 3, stride, 1)[:, 0].nonzero()
    return out_coords, _neighbours(out_coords, in_coords, shape, batch, stride)


def rulebook(in_coords: torch.Tensor, shape, batch: int, stride: int):
    """:func:`rulebook_torch`; on CPU by the numba kernel (the same result, ~5x faster)."""
    if in_coords.device.type == "cpu":
        return rulebook_cpu(in_coords, shape, batch, stride)
    return rulebook_torch(in_coords, shape, batch, stride)


def rulebook_forward(layers, f: torch.Tensor, coords: torch.Tensor, batch: int,
                     shape, traceable: bool = False) -> torch.Tensor:
    """Sparse forward of site features ``f (M, C)`` at ``coords (M, 3)``; returns the dense
    ``(B, C, H', W')`` canvas. ``traceable``: build the rulebooks in torch ops (ONNX export)."""
    build = rulebook_torch if traceable else rulebook
    nbr = None  # SubM layers at one resolution share their rulebook
    for layer in layers:
        if not layer.subm:
            coords, nbr = build(coords, shape, batch, layer.stride)
            shape = out_shape(shape, layer.stride)
        elif nbr is None:
            _, nbr = build(coords, shape, batch, 1)
        f = rulebook_conv(layer, f, nbr)
        if not layer.subm:
            nbr = None
    H, W = shape
    flat = (coords[:, 0] * H + coords[:, 1]) * W + coords[:, 2]
    out = f.new_zeros((batch * H * W, f.shape[1])).index_copy(0, flat, f)
    return out.view(batch, H, W, -1).permute(0, 3, 1, 2)


# --- spconv backend ---------------------------------------------------------------------------

def _spconv_modules(layers) -> list:
    """spconv conv modules mirroring ``layers`` (their own weights are unused)."""
    import spconv.pytorch as spconv

    mods, level = [], 0
    for layer in layers:
        c = layer.conv
        if layer.subm:
            mods.append(spconv.SubMConv2d(c.in_channels, c.out_channels, 3, padding=1,
                                          bias=False, indice_key=f"subm{level}"))
        else:
            level += 1
            mods.append(spconv.SparseConv2d(c.in_channels, c.out_channels, 3, stride=layer.stride,
                                            padding=1, bias=False, indice_key=f"down{level}"))
    return mods


def spconv_forward(layers, spconv_mods, f: torch.Tensor, coords: torch.Tensor, batch: int,
                   shape, training: bool) -> torch.Tensor:
    """spconv forward with the layers' own weights; returns the dense canvas.

    On CPU it runs with one torch thread: spconv 2.3.8's CPU gather-GEMM-scatter gives wrong
    features at some sites of dense-ish grids when torch uses several threads (measured here:
    most 64 x 128 grids at 50 %+ occupancy; see also spconv issue #679), never with one.
    """
    args = (layers, spconv_mods, f, coords, batch, shape, training)
    if f.device.type == "cpu":
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return _spconv_forward(*args)
        finally:
            torch.set_num_threads(threads)
    return _spconv_forward(*args)


def _spconv_forward(layers, spconv_mods, f, coords, batch, shape, training):
    import spconv.pytorch as spconv

    # spconv reads indices as row-major int32 memory (nonzero() may return column-major)
    t = spconv.SparseConvTensor(f, coords.int().contiguous(), list(shape), batch)
    for layer, mod in zip(layers, spconv_mods):
        weight = layer.conv.weight.permute(0, 2, 3, 1).contiguous()  # -> KRSC
        # `_conv_forward` is the call spconv's own `forward` makes, with the weight passed in.
        # (spconv's CPU build takes no bias, so it is added here, on the active sites only)
        t = mod._conv_forward(training, t, weight, None)
        f = t.features if layer.conv.bias is None else t.features + layer.conv.bias
        t = t.replace_feature(layer.post(f))
    return t.dense()


class SparseStage(nn.Module):
    """The sparse blocks of the Sparse-Dense BEV network (paper section III-B).

    Block 1 works at full resolution (SubM conv from the pillar channels); every later block
    halves the resolution with a strided sparse conv; each block then has ``subm_per_block``
    SubM convs. ``forward(canvas, mask, backend)`` returns a dense ``(B, C, H', W')`` canvas,
    zero at the inactive sites.
    """

    def __init__(self, c_in: int, channels: tuple[int, ...], subm_per_block: int = 1,
                 norm: str = "layer"):
        super().__init__()
        layers, c = [], c_in
        for i, c_out in enumerate(channels):
            layers.append(SparseLayer(c, c_out, stride=1 if i == 0 else 2, norm=norm))
            layers += [SparseLayer(c_out, c_out, 1, norm) for _ in range(subm_per_block)]
            c = c_out
        self.layers = nn.ModuleList(layers)
        self.out_channels = c
        self._spconv = None  # built on first use; not submodules, so never in the state dict

    def output_shape(self, shape: tuple[int, int]) -> tuple[int, int]:
        for layer in self.layers:
            shape = out_shape(shape, layer.stride)
        return shape

    def forward(self, pillars, backend: str = "dense") -> torch.Tensor:
        """:class:`~bevnav.perception.pillars.Pillars` -> dense ``(B, C, H', W')``."""
        if backend == "dense":
            return dense_forward(self.layers, *pillars.dense())
        f, coords, batch = pillars.features, pillars.coords, pillars.batch_size
        if coords.shape[0] == 0:  # no active site anywhere: the sparse output is all zeros
            return f.new_zeros((batch, self.out_channels, *self.output_shape(pillars.shape)))
        if backend == "rulebook":
            return rulebook_forward(self.layers, f, coords, batch, pillars.shape)
        if backend == "spconv":
            if not spconv_available():
                raise RuntimeError("backend 'spconv' needs the spconv package (pip install spconv-cuXXX)")
            if self._spconv is None:
                self._spconv = _spconv_modules(self.layers)
            return spconv_forward(self.layers, self._spconv, f, coords, batch, pillars.shape,
                                  self.training)
        raise ValueError(f"unknown sparse backend {backend!r}")
