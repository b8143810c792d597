"""``bevnav export CHECKPOINT --onnx policy.onnx``: the deterministic policy as ONNX.

After writing, the graph is checked in onnxruntime against torch on synthetic clouds
(``--verify N``, default 8); a difference above 1e-4 is an error.
"""

from __future__ import annotations

import argparse
import pathlib

from bevnav.cli import UserError, require_positive
from bevnav.deploy.policy import OnnxPolicy, TorchPolicy

HELP = "export a trained policy to ONNX (cloud, goal, previous action -> action; onnxruntime, no torch)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", help="policy.pt or checkpoint.pt written by `bevnav train`")
    p.add_argument("--onnx", required=True, help="output file, e.g. policy.onnx")
    p.add_argument("--num-points", type=int, default=1024, help="points of the example cloud (any N runs)")
    p.add_argument("--backend", choices=("rulebook", "dense"), default="rulebook",
                   help="sparse layers as gather-GEMM over active sites (default, faster) or masked dense convs")
    p.add_argument("--verify", type=int, default=8, metavar="N",
                   help="compare onnxruntime with torch on N synthetic clouds (0: skip)")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from bevnav.deploy.export import export_onnx

    require_positive(args, "num_points")
    try:
        import onnx  # noqa: F401
    except ImportError:
        raise UserError("export needs the onnx package (pip install onnx onnxruntime)") from None
    torch_policy = TorchPolicy(args.checkpoint)
    out = export_onnx(torch_policy.agent, torch_policy.config, args.onnx, args.num_points,
                      metadata={"source": pathlib.Path(args.checkpoint).name}, backend=args.backend)
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB)")
    if args.verify > 0:
        from bevnav.perception.synthetic import synthetic_cloud

        onnx_policy = OnnxPolicy(out)
        rng = np.random.default_rng(0)
        worst = 0.0
        # a policy with past clouds reads the current cloud and the past ones behind it
        n = torch_policy.history.size(args.num_points) if torch_policy.history else args.num_points
        for _ in range(args.verify):
            pts = synthetic_cloud(rng, n=n).astype(np.float32)
            goal = np.array([rng.uniform(0.2, 8.0), rng.uniform(-np.pi, np.pi)], np.float32)
            prev = np.array([rng.uniform(0, 1), rng.uniform(-1, 1)], np.float32)
            worst = max(worst, float(np.abs(torch_policy(pts, goal, prev) - onnx_policy(pts, goal, prev)).max()))
        if worst > 1e-4:
            raise UserError(f"{out}: onnxruntime and torch disagree by {worst:.2e} (> 1e-4)")
        print(f"verified on {args.verify} synthetic clouds: max |onnx - torch| = {worst:.1e}")
    return 0
