"""CPU kernel (numba) that builds a sparse layer's rulebook: its output sites and, for each, the
rows of its 9 input neighbours.

Why our own kernel: in torch the rulebook of the ``rulebook`` backend is a dense mask of the
canvas, a max-pool (strided layers' output sites), ``nonzero`` and a 3-d advanced-index gather:
about 5 ms of the cpu preset's 8 ms sparse stage at batch 64, every one an op over the whole
``B x H x W`` canvas. Here it is one pass over the active sites. It gives the torch path's
result exactly (:func:`bevnav.perception.sparse.rulebook_torch`): output sites in flat order
``(b * H' + h) * W' + w``, taps in ``(kh, kw)`` row-major order, a missing neighbour pointing
at row ``len(in_coords)`` (the zero row).
"""

from __future__ import annotations

import numpy as np
import torch
from bevnav.jit import njit


@njit(cache=True)
def _rulebook(in_coords, H, W, batch, stride):
    """``in_coords (M, 3)`` = (b, h, w) on an ``H x W`` canvas -> ``out_coords (M', 3)``, ``nbr (M', 9)``.

    ``stride == 1``: a submanifold conv, the outputs are the inputs. Otherwise a strided sparse
    conv (3 x 3, padding 1): output ``o`` reads inputs ``stride * o - 1 .. stride * o + 1``, so
    an input at ``h`` activates the outputs ``ceil((h - 1) / stride) .. floor((h + 1) / stride)``.
    """
    m_in = in_coords.shape[0]
    lookup = np.full((batch, H + 2, W + 2), m_in, np.int64)  # padded by one on every side
    for i in range(m_in):
        lookup[in_coords[i, 0], in_coords[i, 1] + 1, in_coords[i, 2] + 1] = i
    if stride == 1:
        out_coords = in_coords  # read only, as the torch path returns its input
    else:
        Ho, Wo = (H - 1) // stride + 1, (W - 1) // stride + 1
        active = np.zeros((batch, Ho, Wo), np.bool_)
        for i in range(m_in):
            b, h, w = in_coords[i, 0], in_coords[i, 1], in_coords[i, 2]
            for oh in range(max(0, -((1 - h) // stride)), min(Ho - 1, (h + 1) // stride) + 1):
                for ow in range(max(0, -((1 - w) // stride)), min(Wo - 1, (w + 1) // stride) + 1):
                    active[b, oh, ow] = True
        m_out = 0
        for b in range(batch):
            for oh in range(Ho):
                for ow in range(Wo):
                    if active[b, oh, ow]:
                        m_out += 1
        out_coords = np.empty((m_out, 3), np.int64)
        j = 0
        for b in range(batch):
            for oh in range(Ho):
                for ow in range(Wo):
                    if active[b, oh, ow]:
                        out_coords[j, 0], out_coords[j, 1], out_coords[j, 2] = b, oh, ow
                        j += 1
    nbr = np.empty((out_coords.shape[0], 9), np.int64)
    for j in range(out_coords.shape[0]):
        b, oh, ow = out_coords[j, 0], out_coords[j, 1], out_coords[j, 2]
        for kh in range(3):
            for kw in range(3):  # padded position of tap (kh, kw): stride * o - 1 + k + 1
                nbr[j, 3 * kh + kw] = lookup[b, stride * oh + kh, stride * ow + kw]
    return out_coords, nbr


def rulebook_cpu(in_coords: torch.Tensor, shape: tuple[int, int], batch: int, stride: int):
    """``(out_coords, nbr)`` of a layer with ``stride`` over the active CPU sites ``in_coords``."""
    out_coords, nbr = _rulebook(np.ascontiguousarray(in_coords.numpy()), int(shape[0]), int(shape[1]),
                                int(batch), int(stride))
    return torch.from_numpy(out_coords), torch.from_numpy(nbr)
