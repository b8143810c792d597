"""Point-cloud ops and pillars: binning, cropping, decoration, random shift."""

import numpy as np
import pytest
import torch

from bevnav.perception import BEVGrid, crop, in_grid, pillar_index, random_shift
from bevnav.perception.pillars import PillarFeatureNet, decorate


def test_default_grid_is_64_by_128_and_excludes_padding():
    grid = BEVGrid()
    assert grid.shape == (64, 128)
    assert not in_grid(torch.zeros(5, 3), grid).any()


def test_points_on_cell_boundaries_go_to_the_upper_cell():
    grid = BEVGrid(x_range=(0.0, 2.0), y_range=(-1.0, 1.0), z_range=(0.0, 1.0), cell=0.25)
    xs = torch.tensor([0.0, 0.25, 0.5, 1.75])
    pts = torch.stack([xs, torch.full_like(xs, -1.0), torch.full_like(xs, 0.5)], 1)
    ix, iy, valid = pillar_index(pts, grid)
    assert ix.tolist() == [0, 1, 2, 7] and iy.tolist() == [0, 0, 0, 0] and valid.all()
    below = pts.clone()
    below[:, 0] = torch.nextafter(xs, torch.tensor(-1.0))
    assert pillar_index(below, grid)[0].tolist()[1:] == [0, 1, 6]
    assert not pillar_index(below, grid)[2][0]  # just below x_min: out


def test_grid_edges_half_open_in_xy_closed_in_z():
    grid = BEVGrid()
    pts = torch.tensor([[9.6, 0.0, 1.0],    # x_max: out
                        [9.599, 0.0, 1.0],  # in, last row
                        [1.0, 9.6, 1.0],    # y_max: out
                        [1.0, -9.6, 1.0],   # y_min: in, first column
                        [1.0, 0.0, 0.05],   # z_min: in
                        [1.0, 0.0, 2.1],    # z_max: in
                        [1.0, 0.0, 0.049],  # below z_min: out
                        [-0.01, 0.0, 1.0]])  # behind: out
    ix, iy, valid = pillar_index(pts, grid)
    assert valid.tolist() == [False, True, False, True, True, True, False, False]
    assert ix[1] == 63 and iy[3] == 0


def test_binning_matches_float64_reference_on_default_grid():
    rng = np.random.default_rng(0)
    grid = BEVGrid()
    k = rng.integers(0, 64, 500)
    # float32 values at and around the 0.15 m boundaries
    x = (k * 0.15 + rng.choice([-1e-6, 0.0, 1e-6], 500)).astype(np.float32)
    pts = np.stack([x, rng.uniform(-9.6, 9.6, 500), np.ones(500)], 1).astype(np.float32)
    ix, _, valid = pillar_index(torch.from_numpy(pts), grid)
    ref = np.floor(pts[:, 0].astype(np.float64) / 0.15)
    assert np.array_equal(ix.numpy()[valid.numpy()], ref[valid.numpy()].astype(int))


def test_crop_drops_outside_points_single_and_batched():
    pts = torch.tensor([[1.0, 0.0, 1.0], [0.0, 0.0, 0.0], [20.0, 0.0, 1.0], [2.0, -3.0, 0.5]])
    assert torch.equal(crop(pts), pts[[0, 3]])
    batched = crop(pts.expand(2, 4, 3))
    assert batched.shape == (2, 4, 3)
    assert torch.equal(batched[1], torch.stack([pts[0], torch.zeros(3), torch.zeros(3), pts[3]]))


def test_decoration_features_equal_hand_computed_values():
    grid = BEVGrid(x_range=(0.0, 1.0), y_range=(0.0, 1.0), z_range=(0.0, 2.0), cell=0.5)
    pts = torch.tensor([[[0.1, 0.2, 0.3], [0.3, 0.4, 0.9], [0.7, 0.1, 1.0]]])
    features, slot, coords = decorate(pts, grid)
    # pillar (0, 0): mean (0.2, 0.3, 0.6), centre (0.25, 0.25); pillar (1, 0): centre (0.75, 0.25)
    expected = torch.tensor([
        [0.1, 0.2, 0.3, -0.1, -0.1, -0.3, -0.15, -0.05],
        [0.3, 0.4, 0.9, 0.1, 0.1, 0.3, 0.05, 0.15],
        [0.7, 0.1, 1.0, 0.0, 0.0, 0.0, -0.05, -0.15],
    ])
    assert torch.allclose(features, expected, atol=1e-6)
    assert coords.tolist() == [[0, 0, 0], [0, 1, 0]] and slot.tolist() == [0, 0, 1]


def test_pillar_net_max_pools_and_marks_active_pillars():
    grid = BEVGrid(x_range=(0.0, 1.0), y_range=(0.0, 1.0), z_range=(0.0, 2.0), cell=0.5)
    net = PillarFeatureNet(grid, channels=4)
    pts = torch.tensor([[[0.1, 0.2, 0.3], [0.3, 0.4, 0.9], [0.7, 0.1, 1.0], [0, 0, -1.0]]])
    pillars = net(pts)
    features, slot, _ = decorate(pts, grid)
    per_point = torch.relu(net.norm(net.linear(features)))
    assert torch.allclose(pillars.features[0], per_point[:2].amax(0))
    assert torch.allclose(pillars.features[1], per_point[2])
    canvas, mask = pillars.dense()
    assert mask[0, 0].tolist() == [[1.0, 0.0], [1.0, 0.0]]
    assert torch.equal(canvas[0, :, 0, 1], torch.zeros(4))


def test_empty_cloud_gives_no_pillars():
    pillars = PillarFeatureNet(BEVGrid(), 8)(torch.zeros(2, 16, 3))
    assert pillars.features.shape == (0, 8)
    canvas, mask = pillars.dense()
    assert canvas.shape == (2, 8, 64, 128) and mask.sum() == 0


def test_random_shift_is_one_bounded_offset_per_cloud_and_keeps_padding():
    pts = torch.rand(16, 50, 3) * 5 + 0.1
    pts[:, 40:] = 0.0  # padding
    out = random_shift(pts, magnitude=0.1, generator=torch.Generator().manual_seed(0))
    d = out - pts
    assert torch.equal(out[:, 40:], torch.zeros(16, 10, 3))
    shift = d[:, :1]
    assert torch.allclose(d[:, :40], shift.expand(-1, 40, -1), atol=1e-6)  # same per cloud
    assert shift.abs().max() <= 0.1 + 1e-6
    assert torch.unique(shift[:, 0, 0]).numel() == 16  # different clouds, different shifts
    again = random_shift(pts, magnitude=0.1, generator=torch.Generator().manual_seed(0))
    assert torch.equal(out, again)


def test_random_shift_single_cloud_default_magnitude_is_paper_value():
    pts = torch.rand(100, 3) + 0.5
    d = random_shift(pts) - pts
    assert d.abs().max() <= 0.01 + 1e-6 and d.abs().max() > 0


def test_grid_config_round_trips_and_rejects_bad_values():
    grid = BEVGrid(cell=0.3)
    assert BEVGrid.from_dict(grid.to_dict()) == grid and grid.shape == (32, 64)
    with pytest.raises(ValueError):
        BEVGrid(cell=0.7)
    with pytest.raises(TypeError):
        BEVGrid.from_dict({"cel": 0.3})
