"""Encoders: sparse-conv semantics, backend equivalence, invariances, gradients, devices."""

import itertools

import pytest
import torch
import torch.nn.functional as F

from bevnav.perception import (BEVConfig, BEVGrid, DepthCNN, PointNetEncoder, SparseDenseBEV,
                               make_encoder, random_crop, spconv_available)
from bevnav.perception.pillars import Pillars
from bevnav.perception.sparse import SparseLayer, SparseStage
from bevnav.perception.synthetic import synthetic_batch

SMALL = dict(sparse_channels=(8, 16, 16, 32), dense_channels=(32, 32), pfn_channels=8)
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
SPCONV = pytest.mark.skipif(not spconv_available(), reason="spconv not installed")


@pytest.fixture(scope="module")
def clouds():
    return torch.from_numpy(synthetic_batch(4, seed=1))


def _randomize(module, seed=0):
    """Non-trivial norm affine params, so any leak of a norm's bias into inactive sites shows."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in module.named_parameters():
            if "norm" in name:
                p.copy_(torch.randn(p.shape, generator=g) * 0.5 + (1.0 if name.endswith("weight") else 0.0))
    return module


def _brute_force(layer, feats, mask):
    """Reference sparse conv by loops: output sites (SubM: the input sites; strided: every site
    whose 3 x 3 window holds an active input), each from its active inputs only."""
    B, C, H, W = feats.shape
    s = layer.stride
    Ho, Wo = (H - 1) // s + 1, (W - 1) // s + 1
    out = torch.zeros(B, layer.conv.out_channels, Ho, Wo)
    w = layer.conv.weight
    for b, i, j in itertools.product(range(B), range(Ho), range(Wo)):
        taps = [(kh, kw, s * i - 1 + kh, s * j - 1 + kw) for kh in range(3) for kw in range(3)]
        taps = [t for t in taps if 0 <= t[2] < H and 0 <= t[3] < W and mask[b, 0, t[2], t[3]]]
        if (layer.subm and not mask[b, 0, i, j]) or not taps:
            continue
        acc = sum(w[:, :, kh, kw] @ feats[b, :, h, x] for kh, kw, h, x in taps)
        out[b, :, i, j] = layer.post(acc)
    return out


@pytest.mark.parametrize("stride", [1, 2])
@pytest.mark.parametrize("backend", ["dense", "rulebook"] + (["spconv"] if spconv_available() else []))
def test_sparse_layer_matches_brute_force_definition(stride, backend):
    torch.manual_seed(0)
    mask = (torch.rand(2, 1, 7, 9) < 0.3).float()
    feats = torch.randn(2, 3, 7, 9) * mask
    stage = SparseStage(3, (4,), subm_per_block=0)
    stage.layers[0] = _randomize(SparseLayer(3, 4, stride=stride))
    coords = mask[:, 0].nonzero()
    pillars = Pillars(feats.permute(0, 2, 3, 1)[tuple(coords.T)], coords, 2, (7, 9))
    with torch.no_grad():
        got = stage(pillars, backend)
        ref = _brute_force(stage.layers[0], feats, mask)
    assert torch.allclose(got, ref, atol=1e-5)
    # outside the output sites everything is exactly zero (no norm bias / ReLU leak)
    out_mask = mask if stride == 1 else F.max_pool2d(mask, 3, 2, 1)
    assert torch.equal(got * (1 - out_mask), torch.zeros_like(got))


@pytest.mark.parametrize("preset", ["paper", "cpu"])
def test_backends_agree_with_the_same_weights(clouds, preset):
    enc = _randomize(SparseDenseBEV(preset)).eval()
    with torch.no_grad():
        ref = enc(clouds, backend="dense")
        assert torch.allclose(enc(clouds, backend="rulebook"), ref, atol=1e-4)
        if spconv_available():
            assert torch.allclose(enc(clouds, backend="spconv"), ref, atol=1e-4)


@SPCONV
def test_spconv_bev_map_matches_dense_site_by_site(clouds):
    enc = _randomize(SparseDenseBEV("cpu"))
    with torch.no_grad():
        _, a = enc(clouds, backend="dense", return_bev=True)
        _, b = enc(clouds, backend="spconv", return_bev=True)
    assert torch.allclose(a, b, atol=1e-4)


def test_dense_and_rulebook_gradients_agree(clouds):
    enc = _randomize(SparseDenseBEV(**SMALL))
    grads = []
    for backend in ("dense", "rulebook"):
        enc.zero_grad()
        enc(clouds, backend=backend).square().sum().backward()
        grads.append([p.grad.clone() for p in enc.parameters()])
    for a, b in zip(*grads):
        assert torch.allclose(a, b, atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("name", ["bev", "pointnet", "depth"])
def test_gradients_reach_every_parameter(name, clouds):
    enc = make_encoder(name, "cpu")
    x = torch.rand(4, 3, 84, 84) if name == "depth" else clouds
    enc(x).square().sum().backward()
    for pname, p in enc.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, pname


@pytest.mark.parametrize("make", [lambda: SparseDenseBEV(**SMALL, backend="dense"),
                                  lambda: SparseDenseBEV(**SMALL, backend="rulebook"),
                                  lambda: PointNetEncoder("cpu")])
def test_point_order_does_not_matter(make, clouds):
    enc = make()
    perm = torch.randperm(clouds.shape[1], generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        assert torch.allclose(enc(clouds), enc(clouds[:, perm]), atol=1e-5)


@pytest.mark.parametrize("make", [lambda: SparseDenseBEV(**SMALL, backend="dense"),
                                  lambda: SparseDenseBEV(**SMALL, backend="rulebook"),
                                  lambda: PointNetEncoder("cpu")])
def test_empty_cloud_works_and_a_cloud_ignores_its_batch(make, clouds):
    """Zero valid points is fine; with per-site/per-point norms a cloud's features do not
    depend on the other clouds of its batch (acting at batch 1 = updating at batch 64)."""
    enc = make()
    batch = torch.cat([torch.zeros(1, 1024, 3), clouds])
    with torch.no_grad():
        out = enc(batch)
        assert torch.isfinite(out).all() and out.shape == (5, enc.out_dim)
        assert torch.allclose(out[0], enc(torch.zeros(1024, 3))[0], atol=1e-6)
        assert torch.allclose(out[2], enc(clouds[1])[0], atol=1e-5)
    enc(torch.zeros(2, 1024, 3)).sum().backward()  # backward through an empty batch


def test_encoder_sees_only_the_grid(clouds):
    enc = SparseDenseBEV(**SMALL)
    noisy = clouds.clone()
    noisy[:, :50] = torch.tensor([-5.0, 0.0, 1.0])  # behind the robot: outside the grid
    with torch.no_grad():
        kept = torch.cat([clouds[:, 50:], torch.zeros(4, 50, 3)], 1)
        assert torch.allclose(enc(noisy), enc(kept), atol=1e-5)
        assert not torch.allclose(enc(clouds), enc(kept), atol=1e-5)


def test_presets_keep_the_architecture_shape():
    paper, cpu = SparseDenseBEV("paper"), SparseDenseBEV("cpu")
    assert paper.config.sparse_channels == (16, 32, 64, 128) and paper.config.dense_channels == (128,) * 3
    assert paper.out_dim == 128 and paper.bev_shape == (8, 16)
    assert cpu.grid == paper.grid and cpu.bev_shape == paper.bev_shape
    assert len(cpu.config.sparse_channels) == 4 and len(cpu.config.dense_channels) >= 1
    n = lambda m: sum(p.numel() for p in m.parameters())
    assert n(cpu) < n(paper) / 5


def test_config_overrides_and_dict_round_trip():
    enc = SparseDenseBEV("cpu", grid=BEVGrid(cell=0.3))
    assert enc.grid.shape == (32, 64) and enc.bev_shape == (4, 8)
    cfg = BEVConfig.from_dict(enc.config.to_dict())
    assert cfg == enc.config and isinstance(cfg.sparse_channels, tuple)
    assert SparseDenseBEV(config=cfg.to_dict()).config == cfg
    with pytest.raises(ValueError):
        SparseDenseBEV("huge")
    with pytest.raises(ValueError):
        SparseDenseBEV(backend="cudnn")


def test_state_dict_is_the_same_for_every_backend(clouds):
    a = SparseDenseBEV(**SMALL, backend="dense")
    b = SparseDenseBEV(**SMALL, backend="rulebook")
    b.load_state_dict(a.state_dict())
    with torch.no_grad():
        assert torch.allclose(a(clouds), b(clouds), atol=1e-4)


def test_depth_cnn_shapes_and_per_image_crops():
    enc = DepthCNN("paper")
    assert enc.out_dim == 32 * 35 * 35
    imgs = torch.rand(6, 3, 100, 100)
    crops = random_crop(imgs, 84, generator=torch.Generator().manual_seed(0))
    assert crops.shape == (6, 3, 84, 84) and enc(crops).shape == (6, enc.out_dim)
    offsets = {next((dy, dx) for dy in range(17) for dx in range(17)
                    if torch.equal(imgs[i, :, dy:dy + 84, dx:dx + 84], crops[i])) for i in range(6)}
    assert len(offsets) > 1


def test_rectangular_depth_crops_keep_a_window_of_the_image_and_fit_the_cnn():
    from bevnav.perception import center_crop

    enc = DepthCNN("cpu", image_size=(50, 67))
    imgs = torch.rand(8, 3, 60, 80)
    crops = random_crop(imgs, (50, 67), generator=torch.Generator().manual_seed(1))
    assert crops.shape == (8, 3, 50, 67) and enc(crops).shape == (8, enc.out_dim) == (8, 16 * 18 * 27)
    for i in range(8):  # each crop is one window of its own image, offsets within the 10 x 13 slack
        assert any(torch.equal(imgs[i, :, dy:dy + 50, dx:dx + 67], crops[i]) for dy in range(11) for dx in range(14))
    assert torch.equal(center_crop(imgs, (50, 67)), imgs[..., 5:55, 6:73])


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("name", ["bev", "pointnet"])
def test_runs_on_device_and_matches_cpu(device, name, clouds):
    enc = make_encoder(name, "cpu")
    with torch.no_grad():
        ref = enc(clouds)
        out = enc.to(device)(clouds.to(device))
    assert out.device.type == device
    assert torch.allclose(out.cpu(), ref, atol=1e-4)


def _post(x, y, n=64):
    """A thin vertical post of ``n`` points at (x, y), 0.1-0.6 m high."""
    z = torch.linspace(0.1, 0.6, n)
    return torch.stack([torch.full((n,), x), torch.full((n,), y), z], dim=1)


def test_flatten_pool_puts_an_obstacle_left_or_right_into_different_cells():
    # the same post 1.2 m to the left or to the right: the flattened latent keeps the BEV
    # map's cells apart, so the head can tell which side the obstacle is on and steer
    torch.manual_seed(0)
    net = _randomize(SparseDenseBEV(**SMALL, pool="flatten", backend="dense"))
    s, bev = net(torch.stack([_post(3.0, 1.2), _post(3.0, -1.2)]), return_bev=True)
    assert s.shape == (2, net.out_dim)
    # the cells where the two maps differ most lie in the left and the right half respectively
    diff = (bev[0] - bev[1]).abs().sum(0)  # (H', W'); columns run along y (left = high index)
    W = diff.shape[1]
    assert diff[:, W // 2:].sum() > 0 and diff[:, :W // 2].sum() > 0
    assert not torch.allclose(s[0], s[1], atol=1e-3)


def test_flatten_pool_matches_the_bev_map_and_the_traceable_forward(clouds):
    net = _randomize(SparseDenseBEV(**SMALL, pool="flatten", backend="rulebook"))
    s, bev = net(clouds, return_bev=True)
    assert net.out_dim == bev.shape[1] * bev.shape[2] * bev.shape[3]
    assert torch.equal(s, bev.flatten(1))
    assert torch.allclose(net.forward_traceable(clouds), s, atol=1e-5)


def test_unknown_pool_is_a_clear_error():
    with pytest.raises(ValueError, match="BEVConfig.pool"):
        SparseDenseBEV(**SMALL, pool="mean")


def _assert_same_output_and_gradients(net, ref, batch):
    """``net`` and ``ref`` (the same weights) give the same output on ``batch`` and, for a random
    weighting of it, the same gradient of every parameter, none of them zero. The two sum the
    points' contributions in other orders, so gradients agree to rounding: 5e-7 of their max."""
    weights = torch.randn(batch.shape[0], net.out_dim, generator=torch.Generator().manual_seed(0))
    out, out_ref = net(batch), ref(batch)
    (out * weights).sum().backward()
    (out_ref * weights).sum().backward()
    assert torch.allclose(out, out_ref, atol=1e-6)
    for (name, p), p_ref in zip(net.named_parameters(), ref.parameters()):
        assert p.grad.abs().sum() > 0, name
        assert torch.allclose(p.grad, p_ref.grad, rtol=1e-4, atol=1e-6 * p_ref.grad.abs().max()), name


def test_pointnet_autograd_on_its_max_points_only_gives_the_reference_gradients(clouds):
    """The default CPU path runs the MLP with autograd on the points that hold a max only; the
    output and every parameter's gradient must match autograd through every point."""
    from bevnav.perception.pillar_kernels import segment_argmax_rows
    from bevnav.perception.pointcloud import in_grid

    torch.manual_seed(0)  # the init
    enc = PointNetEncoder("cpu")
    _randomize(enc)
    ref = PointNetEncoder("cpu")
    ref.load_state_dict(enc.state_dict())
    ref.grad_max_points_only = False
    batch = torch.cat([torch.zeros(1, 1024, 3), clouds])  # an empty cloud too
    _assert_same_output_and_gradients(enc, ref, batch)
    # and it is a real subset: far fewer points than the valid ones go through autograd
    valid = in_grid(batch, enc.config.grid)
    cloud = torch.arange(batch.shape[0]).unsqueeze(1).expand_as(valid)[valid]
    with torch.no_grad():
        rows = segment_argmax_rows(enc.mlp(batch[valid]), cloud, batch.shape[0], empty=0.0)
    assert 0 < len(rows) < 0.5 * int(valid.sum())


@pytest.mark.parametrize("preset", ["cpu", "paper"])
def test_pillar_net_autograd_on_its_max_points_only_gives_the_reference_gradients(clouds, preset):
    """The CPU pillar net runs its point MLP with autograd on the points that hold a pillar's
    max only; the whole encoder's output and every parameter's gradient must match autograd
    through every point."""
    from bevnav.perception.pillar_kernels import segment_argmax_rows
    from bevnav.perception.pillars import decorate

    torch.manual_seed(0)  # the init
    net = _randomize(SparseDenseBEV(preset, backend="rulebook"))
    ref = SparseDenseBEV(preset, backend="rulebook")
    ref.load_state_dict(net.state_dict())
    ref.pillars.grad_max_points_only = False
    _assert_same_output_and_gradients(net, ref, clouds)
    # a real subset: fewer points than the valid ones go through autograd
    features, slot, coords = decorate(clouds, net.pillars.grid)
    with torch.no_grad():
        rows = segment_argmax_rows(net.pillars.point_features(features), slot, coords.shape[0])
    assert 0 < len(rows) < features.shape[0]
    with torch.no_grad():  # and without autograd, every point, as before
        assert torch.equal(net(clouds), ref(clouds))


@pytest.mark.parametrize("preset", ["cpu", "paper"])
def test_pillar_point_features_without_autograd_match_the_modules(clouds, preset):
    """Without autograd the pillar net's Linear-LayerNorm-ReLU runs as a folded, in-place path;
    it must give the modules' features (to float rounding), leave its input alone, and the
    autograd path must still be the modules (gradients reach the norm's parameters)."""
    from bevnav.perception.pillars import decorate

    torch.manual_seed(0)
    pfn = _randomize(SparseDenseBEV(preset, backend="rulebook")).pillars
    features, _, _ = decorate(clouds, pfn.grid)
    features = torch.cat([features, features[:50] + 40.0])  # rows with a large common offset too
    kept = features.clone()
    ref = torch.relu(pfn.norm(pfn.linear(features)))  # autograd on: the modules
    with torch.no_grad():
        fast = pfn.point_features(features)
    assert torch.equal(features, kept)
    assert (fast > 0).any() and (fast == 0).any()  # the ReLU cuts some channels, not all
    assert torch.allclose(fast, ref.detach(), rtol=1e-4, atol=1e-5)
    pfn.point_features(features).sum().backward()
    assert pfn.norm.weight.grad.abs().sum() > 0 and pfn.linear.weight.grad.abs().sum() > 0
