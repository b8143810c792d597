"""Deployment latency for one cloud, one thread: torch vs onnxruntime (prints JSON).

For each policy (a checkpoint given with ``--checkpoint``, else untrained ``sac-b`` agents at
the ``cpu`` and ``paper`` presets: latency does not depend on the weights), on clouds recorded
in Square-World:

* ``torch``: the checkpoint as ``bevnav ros-node --checkpoint`` runs it (``rulebook`` backend);
* ``torch_traceable``: the graph that is exported (rulebook sparse layers), run in torch;
* ``onnxruntime``: ``bevnav ros-node --onnx`` (the exported graph, ``intra_op_num_threads=1``);
* ``onnxruntime_dense``: the same with ``bevnav export --backend dense`` (masked dense convs);
* ``prepare_cloud``: the numpy step before the policy (a raw 80 x 60 camera cloud -> 1024 points).

Each number is the median over ``--repeats`` calls (after ``--warmup`` calls), in ms.

Run: ``NUMBA_NUM_THREADS=1 bevnav bench onnx --json benchmarks/results/onnx.json`` (needs onnxruntime).
"""

from __future__ import annotations

import argparse
import pathlib
import platform
import statistics
import tempfile
import time

import numpy as np

from bevnav.deploy.cloud import CloudConfig, prepare_cloud
from bevnav.deploy.policy import OnnxPolicy, TorchPolicy
from bevnav.ros.sim import SimCore, sensor_to_base


def _median_ms(fns: dict, inputs, warmup: int, repeats: int) -> dict:
    """Median ms per call of each function, called in turn on the same input (interleaved, so
    a load change on a shared machine hits all of them alike)."""
    for i in range(warmup):
        for fn in fns.values():
            fn(*inputs[i % len(inputs)])
    times = {k: [] for k in fns}
    for i in range(repeats):
        args = inputs[i % len(inputs)]
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn(*args)
            times[k].append(time.perf_counter() - t0)
    return {k: 1e3 * statistics.median(v) for k, v in times.items()}


def _recorded(n: int):
    """``n`` observations and raw camera clouds of a Square-World drive (random actions)."""
    sim = SimCore("square", seed=0)
    rng = np.random.default_rng(0)
    obs, raws = [], []
    while len(obs) < n:
        sim.step(rng.uniform(0, 1), rng.uniform(-1, 1))
        if sim.status != "running":
            sim.reset()
            continue
        o = sim.env._last_obs
        obs.append((o["points"], o["goal"], o["prev_action"]))
        raws.append(sim.cloud())
    return obs, raws


def bench(checkpoint: str | None, repeats: int, warmup: int) -> dict:
    import torch

    from bevnav.deploy.export import DeterministicPolicy, export_onnx
    from bevnav.rl.sac import SACAgent
    from bevnav.runs import export_policy, make_config
    from bevnav.sim import D435

    torch.set_num_threads(1)
    obs, raws = _recorded(50)
    tmp = pathlib.Path(tempfile.mkdtemp())
    if checkpoint:
        policies = {pathlib.Path(checkpoint).parent.name or checkpoint: pathlib.Path(checkpoint)}
    else:
        policies = {}
        for preset in ("cpu", "paper"):
            torch.manual_seed(0)
            cfg = make_config("sac-b", preset)
            policies[f"sac-b-{preset}-untrained"] = tmp / f"{preset}.pt"
            export_policy(policies[f"sac-b-{preset}-untrained"], SACAgent(cfg.sac), cfg, step=0)
    results = {}
    for name, path in policies.items():
        tp = TorchPolicy(path, threads=1)
        onnx_path = export_onnx(tp.agent, tp.config, tmp / f"{name}.onnx")
        op = OnnxPolicy(onnx_path, threads=1)
        op_dense = OnnxPolicy(export_onnx(tp.agent, tp.config, tmp / f"{name}-dense.onnx", backend="dense"), threads=1)
        traceable = DeterministicPolicy(tp.agent).eval()

        def torch_traceable(p, g, a):
            with torch.inference_mode():
                return traceable(torch.as_tensor(p)[None], torch.as_tensor(g)[None], torch.as_tensor(a)[None])

        diff = max(float(np.abs(tp(*o) - q(*o)).max()) for o in obs for q in (op, op_dense))
        ms = _median_ms({"torch_ms": tp, "torch_traceable_ms": torch_traceable, "onnxruntime_ms": op,
                         "onnxruntime_dense_ms": op_dense}, obs, warmup, repeats)
        results[name] = {
            "method": tp.config.method, "preset": tp.config.sac.preset, "encoder": tp.config.sac.encoder, **ms,
            "onnx_file_kib": round(onnx_path.stat().st_size / 1024, 1),
            "max_abs_action_diff": diff,
        }
        r = results[name]
        r["onnx_speedup_vs_torch"] = round(r["torch_ms"] / r["onnxruntime_ms"], 2)
    rng = np.random.default_rng(0)
    to_base, cfg = sensor_to_base(D435), CloudConfig()
    prep = _median_ms({"p": lambda c: prepare_cloud(c, to_base, rng, cfg)}, [(c,) for c in raws], warmup, repeats)["p"]
    import onnxruntime

    return {"benchmark": "onnx", "repeats": repeats, "warmup": warmup, "threads": 1,
            "clouds": "50 recorded Square-World observations (1024 points)",
            "prepare_cloud_ms": prep, "policies": results,
            "versions": {"torch": torch.__version__, "onnxruntime": onnxruntime.__version__,
                         "python": platform.python_version()},
            "machine": f"{platform.machine()}, {__import__('os').cpu_count()} cores"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", default=None, help="a policy.pt to time (default: untrained cpu and paper agents)")
    p.add_argument("--repeats", type=int, default=300)
    p.add_argument("--warmup", type=int, default=30)
    p.add_argument("--note", default=None, help="a note stored in the JSON (e.g. the machine's load)")


def run(args: argparse.Namespace) -> dict:
    out = bench(args.checkpoint, args.repeats, args.warmup)
    if args.note:
        out["note"] = args.note
    return out
