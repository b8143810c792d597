"""ONNX export: the static-shape encoder path equals the training backends, and the exported
graph's actions equal torch's on recorded observations."""

import numpy as np
import pytest
import torch

from bevnav.cli import main
from bevnav.errors import BevnavError
from bevnav.perception import SparseDenseBEV
from bevnav.perception.pillars import dense_pillar_canvas
from bevnav.perception.pointnet import PointNetEncoder
from bevnav.perception.synthetic import synthetic_batch
from bevnav.rl.sac import SACAgent
from bevnav.runs import export_policy, make_config

pytest.importorskip("onnxruntime", reason="ONNX tests need onnxruntime (pip install onnx onnxruntime)")
pytest.importorskip("onnx", reason="ONNX tests need onnx (pip install onnx onnxruntime)")

from bevnav.deploy.policy import OnnxPolicy, TorchPolicy  # noqa: E402


def _clouds():
    """Synthetic clouds, one of padding only, one with points outside the grid."""
    pts = torch.as_tensor(synthetic_batch(3, seed=1))
    out = pts.clone()
    out[2, :100] = torch.tensor([-1.0, 0.0, 0.5])  # behind the robot: outside the grid
    out[2, 100:120] = torch.tensor([3.0, 0.0, 5.0])  # above z_max
    return torch.cat([out, torch.zeros(1, pts.shape[1], 3)])


def test_static_pillar_canvas_equals_the_sparse_pillars_dense_canvas():
    torch.manual_seed(0)
    enc = SparseDenseBEV(preset="cpu")
    pts = _clouds()
    canvas, mask = dense_pillar_canvas(enc.pillars, pts)
    ref_canvas, ref_mask = enc.pillars(pts).dense()
    assert torch.equal(mask, ref_mask)
    torch.testing.assert_close(canvas, ref_canvas, atol=1e-5, rtol=0)


@pytest.mark.parametrize("preset", ["cpu", "paper"])
def test_forward_traceable_equals_every_cpu_backend(preset):
    torch.manual_seed(0)
    enc = SparseDenseBEV(preset=preset).eval()
    pts = _clouds()
    with torch.no_grad():
        ref = enc(pts, backend="rulebook")
        torch.testing.assert_close(enc(pts, backend="dense"), ref, atol=1e-5, rtol=0)
        for backend in ("rulebook", "dense"):
            torch.testing.assert_close(enc.forward_traceable(pts, backend), ref, atol=1e-5, rtol=0)
            for i in range(len(pts)):  # batch 1 (the export's), the empty cloud included
                torch.testing.assert_close(enc.forward_traceable(pts[i:i + 1], backend), ref[i:i + 1], atol=1e-5,
                                           rtol=0)


def test_pointnet_forward_traceable_equals_forward():
    torch.manual_seed(0)
    enc = PointNetEncoder(preset="cpu")
    pts = _clouds()
    with torch.no_grad():
        torch.testing.assert_close(enc.forward_traceable(pts), enc(pts), atol=1e-6, rtol=0)


@pytest.fixture(scope="module")
def recorded_observations():
    """40 observations of a Square-World episode under random actions (with resets)."""
    import bevnav

    env = bevnav.make_env("square", seed=3)
    obs, _ = env.reset()
    rng = np.random.default_rng(0)
    out = [obs]
    while len(out) < 40:
        obs, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 2))
        out.append(obs)
        if term or trunc:
            obs, _ = env.reset()
    return out


def _tiny_policy(tmp_path, method, seed=0, **sac):
    torch.manual_seed(seed)
    cfg = make_config(method, "cpu", sac_overrides={"hidden_dim": 32, **sac})
    agent = SACAgent(cfg.sac)
    # nudge the actor off its near-zero init so actions differ between observations
    with torch.no_grad():
        for p in agent.actor.parameters():
            p.mul_(3.0)
    path = tmp_path / f"{method}.pt"
    export_policy(path, agent, cfg, step=0)
    return path


@pytest.mark.parametrize("method, backend, pool", [("sac-b", "rulebook", "max"), ("sac-b", "dense", "max"),
                                                  ("sac-p", "rulebook", "max"), ("sac-b", "rulebook", "flatten")])
def test_onnx_actions_equal_torch_actions_on_recorded_observations(tmp_path, method, backend, pool,
                                                                    recorded_observations):
    ckpt = _tiny_policy(tmp_path, method, **({"pool": pool} if pool != "max" else {}))
    onnx_path = tmp_path / "policy.onnx"
    assert main(["export", str(ckpt), "--onnx", str(onnx_path), "--verify", "2", "--backend", backend]) == 0
    torch_policy, onnx_policy = TorchPolicy(ckpt), OnnxPolicy(onnx_path)
    assert onnx_policy.config["method"] == method
    a_t = np.array([torch_policy(o["points"], o["goal"], o["prev_action"]) for o in recorded_observations])
    a_o = np.array([onnx_policy(o["points"], o["goal"], o["prev_action"]) for o in recorded_observations])
    assert a_t.std(axis=0).min() > 1e-3  # the observations do move the actions
    np.testing.assert_allclose(a_o, a_t, atol=1e-4, rtol=0)
    # any cloud size runs (the point axis is dynamic), an empty cloud too
    o = recorded_observations[0]
    for pts in (o["points"][:300], np.zeros((1024, 3), np.float32)):
        np.testing.assert_allclose(onnx_policy(pts, o["goal"], o["prev_action"]),
                                   torch_policy(pts, o["goal"], o["prev_action"]), atol=1e-4, rtol=0)


def test_export_of_a_missing_checkpoint_is_a_one_line_error(tmp_path, capsys):
    assert main(["export", str(tmp_path / "nope.pt"), "--onnx", str(tmp_path / "p.onnx")]) == 2
    err = capsys.readouterr().err.strip()
    assert "no such checkpoint" in err and len(err.splitlines()) == 1


def test_a_bad_onnx_file_is_a_one_line_error(tmp_path):
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(BevnavError, match="not a loadable ONNX model"):
        OnnxPolicy(bad)
    with pytest.raises(BevnavError, match="no such ONNX file"):
        OnnxPolicy(tmp_path / "missing.onnx")


def test_a_depth_image_policy_is_refused(tmp_path):
    cfg = make_config("dmcl", "cpu", sac_overrides={"hidden_dim": 32})
    path = tmp_path / "dmcl.pt"
    export_policy(path, SACAgent(cfg.sac), cfg, step=0)
    with pytest.raises(BevnavError, match="depth images"):
        TorchPolicy(path)


def test_running_an_onnx_policy_imports_no_torch(tmp_path):
    import subprocess
    import sys

    ckpt = _tiny_policy(tmp_path, "sac-b")
    onnx_path = tmp_path / "policy.onnx"
    assert main(["export", str(ckpt), "--onnx", str(onnx_path), "--verify", "0"]) == 0
    code = ("import sys, numpy as np, bevnav.ros.node, bevnav.commands.ros_node\n"
            "from bevnav.deploy.policy import OnnxPolicy\n"
            f"a = OnnxPolicy({str(onnx_path)!r})(np.zeros((1024, 3), np.float32), np.ones(2), np.zeros(2))\n"
            "assert a.shape == (2,) and 'torch' not in sys.modules, sorted(m for m in sys.modules if 'torch' in m)[:3]")
    subprocess.run([sys.executable, "-c", code], check=True, env={"NUMBA_NUM_THREADS": "1", "PATH": ""})
