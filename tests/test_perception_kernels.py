"""The numba CPU kernels of the encoder give what the torch ops (every other device) give."""

import numpy as np
import pytest
import torch

from bevnav.perception import BEVGrid
from bevnav.perception.pillar_kernels import decorate_cpu, segment_max_cpu
from bevnav.perception.pillars import decorate_torch
from bevnav.perception.rulebook_kernels import rulebook_cpu
from bevnav.perception.sparse import out_shape, rulebook_torch
from bevnav.perception.synthetic import synthetic_batch


def _clouds(dtype=torch.float32):
    pts = torch.from_numpy(synthetic_batch(6, seed=3, n=700)).to(dtype)
    pts[2] = 0.0  # a cloud of padding only
    # points exactly on cell boundaries, on the z limits and just outside the grid
    edge = torch.tensor([[0.0, -9.6, 0.05], [0.15, 0.0, 2.1], [9.6, 0.0, 1.0], [3.0, 9.6, 1.0],
                         [4.5, -0.15, 0.049], [1.35, 2.85, 1.0]], dtype=dtype)
    pts[4, :6] = edge
    return pts


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_decorate_kernel_matches_torch(dtype):
    grid = BEVGrid()
    pts = _clouds(dtype)
    f_ref, slot_ref, coords_ref = decorate_torch(pts, grid)
    f, slot, coords = decorate_cpu(pts, grid)
    assert torch.equal(coords, coords_ref) and torch.equal(slot, slot_ref)
    assert f.dtype == dtype and torch.equal(f, f_ref)  # bit for bit: a policy acts the same on CPU


def test_decorate_kernel_with_no_valid_point():
    f, slot, coords = decorate_cpu(torch.zeros(3, 10, 3), BEVGrid())
    assert f.shape == (0, 8) and slot.shape == (0,) and coords.shape == (0, 3)


def test_segment_max_matches_scatter_reduce_forward_and_backward():
    g = torch.Generator().manual_seed(0)
    P, M, C = 400, 37, 5
    slot = torch.cat([torch.arange(M), torch.randint(0, M, (P - M,), generator=g)])
    y = torch.randn(P, C, generator=g, dtype=torch.float64)  # no ties
    grad = torch.randn(M, C, generator=g, dtype=torch.float64)
    y1, y2 = y.clone().requires_grad_(True), y.clone().requires_grad_(True)
    ref = y1.new_zeros((M, C)).scatter_reduce(0, slot.unsqueeze(1).expand_as(y1), y1, "amax", include_self=False)
    out = segment_max_cpu(y2, slot, M)
    assert torch.equal(out, ref)
    ref.backward(grad)
    out.backward(grad)
    assert torch.equal(y2.grad, y1.grad)
    assert torch.autograd.gradcheck(lambda t: segment_max_cpu(t, slot, M), (y.clone().requires_grad_(True),))


def test_segment_max_gives_a_tie_to_its_first_point():
    y = torch.tensor([[1.0], [3.0], [3.0]], requires_grad=True)
    segment_max_cpu(y, torch.zeros(3, dtype=torch.long), 1).sum().backward()
    assert y.grad[:, 0].tolist() == [0.0, 1.0, 0.0]


@pytest.mark.parametrize("shape,stride,density", [((64, 128), 2, 0.01), ((7, 5), 2, 0.3), ((9, 4), 3, 0.5),
                                                  ((6, 6), 1, 0.3), ((1, 1), 2, 1.0), ((5, 8), 1, 0.0)])
def test_rulebook_kernel_matches_torch(shape, stride, density):
    g = torch.Generator().manual_seed(1)
    coords = (torch.rand(3, *shape, generator=g) < density).nonzero()
    out_ref, nbr_ref = rulebook_torch(coords, shape, 3, stride)
    out, nbr = rulebook_cpu(coords, shape, 3, stride)
    assert torch.equal(out, out_ref) and torch.equal(nbr, nbr_ref)
    if len(out):  # every output site lies on the strided canvas and sees an active input
        assert (out[:, 1] < out_shape(shape, stride)[0]).all() and (nbr < len(coords)).any(1).all()


def test_rulebook_kernel_on_the_encoder_pillars():
    grid = BEVGrid()
    _, _, coords = decorate_cpu(_clouds(), grid)
    shape = grid.shape
    for stride in (1, 2, 2, 2):
        out_ref, nbr_ref = rulebook_torch(coords, shape, 6, stride)
        out, nbr = rulebook_cpu(coords, shape, 6, stride)
        assert torch.equal(out, out_ref) and torch.equal(nbr, nbr_ref)
        coords, shape = out, out_shape(shape, stride)
    assert np.prod(shape) == 8 * 16


def test_segment_max_from_a_start_value_matches_scatter_reduce_include_self():
    g = torch.Generator().manual_seed(2)
    slot = torch.tensor([0, 0, 2, 2, 2])  # segment 1 has no row
    y = torch.randn(5, 4, generator=g, dtype=torch.float64)
    y1, y2 = y.clone().requires_grad_(True), y.clone().requires_grad_(True)
    ref = y1.new_zeros((3, 4)).scatter_reduce(0, slot.unsqueeze(1).expand_as(y1), y1, "amax")
    out = segment_max_cpu(y2, slot, 3, empty=0.0)
    assert torch.equal(out, ref) and torch.equal(out[1], torch.zeros(4))
    grad = torch.randn(3, 4, generator=g, dtype=torch.float64)
    ref.backward(grad)
    out.backward(grad)
    assert torch.equal(y2.grad, y1.grad)  # no ties with the start value 0 here
