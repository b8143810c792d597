"""What do trained agents' latents know about free space? A frozen-encoder probe of RL policies.

``experiments/pool_probe.py`` trains encoders *for* the probe task; this one freezes the encoders of
trained policies (``policy.pt`` files) and asks how well their 50-d latent ``s_t`` (what actor
and critic see) predicts the free distance in 5 bearing sectors of the same clouds (the
labels of ``pool_probe.py``: obstacle-height points, clipped at 4 m). Two probes on the frozen
latents, fitted on 85 % of the clouds and scored by R^2 on the rest:

- ``linear``: ridge regression (lambda 1, closed form);
- ``mlp``: one hidden layer of 256, 2,000 Adam steps at batch 256, lr 1e-3.

``random-max`` / ``random-flatten`` are untrained ``cpu``-preset encoders, the floor: a random
convolutional encoder already carries some geometry. Clouds: Square-World with uniform random
actions (``--steps`` x 8 envs), so no policy's own state distribution is favoured.

    python experiments/latent_probe.py sac-b=artifacts/runs/sac-b-flat-square-s0/policy.pt \\
        bevnav=artifacts/runs/reproduce/bevnav-s0/policy.pt random-flatten --json docs/latent_probe.json

(`make policies` first: the reproduce runs' policies live on the `policies` branch.)

About 10 s per policy on one core after a 30 s data collection. (The sac-b development policy
left the tree: artifacts/README.md says how to bring it back.)
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np
import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from pool_probe import SECTORS, collect, sector_clearance  # noqa: E402  (the same data and labels)

RANDOM = {"random-max": "max", "random-flatten": "flatten"}


def encoder_of(spec: str):
    """``NAME=PATH``, ``PATH`` or ``random-max`` / ``random-flatten`` -> (name, encoder, step)."""
    from bevnav.rl.networks import Encoder
    from bevnav.runs import load_policy

    if spec in RANDOM:
        torch.manual_seed(0)
        return spec, Encoder("bev", "cpu", 50, pool=RANDOM[spec]).eval(), 0
    name, _, path = spec.rpartition("=")
    path = pathlib.Path(path)
    if not path.exists():
        raise SystemExit(f"latent_probe: {path} does not exist")
    agent, cfg = load_policy(path)
    if cfg.sac.encoder != "bev":
        raise SystemExit(f"latent_probe: {path} has a {cfg.sac.encoder} encoder; this probe reads point clouds")
    return name or path.parent.name, agent.encoder, agent.step


@torch.no_grad()
def latents(encoder, clouds: torch.Tensor, batch: int = 128) -> np.ndarray:
    return torch.cat([encoder(clouds[i:i + batch]) for i in range(0, len(clouds), batch)]).numpy()


def r2(pred: np.ndarray, y: np.ndarray) -> np.ndarray:
    return 1.0 - ((pred - y) ** 2).mean(0) / y.var(0)


def linear_probe(x_tr, y_tr, x_te, y_te, lam: float = 1.0) -> np.ndarray:
    """Ridge regression with a bias (not penalised); R^2 per sector on the held-out clouds."""
    a = np.c_[x_tr, np.ones(len(x_tr))]
    reg = lam * np.eye(a.shape[1])
    reg[-1, -1] = 0.0
    w = np.linalg.solve(a.T @ a + reg, a.T @ y_tr)
    return r2(np.c_[x_te, np.ones(len(x_te))] @ w, y_te)


def mlp_probe(x_tr, y_tr, x_te, y_te, steps: int = 2000, seed: int = 0) -> np.ndarray:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = torch.nn.Sequential(torch.nn.Linear(x_tr.shape[1], 256), torch.nn.ReLU(), torch.nn.Linear(256, SECTORS))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    xt, yt = torch.from_numpy(x_tr), torch.from_numpy(y_tr)
    for _ in range(steps):
        b = torch.from_numpy(rng.integers(0, len(xt), 256))
        loss = ((net(xt[b]) - yt[b]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return r2(net(torch.from_numpy(x_te)).numpy(), y_te)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("policies", nargs="+",
                   help="NAME=PATH or PATH of a policy.pt / checkpoint, or random-max, random-flatten")
    p.add_argument("--steps", type=int, default=400, help="random-action vector steps of 8 envs (default 400)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="write the results here")
    args = p.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    clouds_np = collect(args.steps, 8, args.seed)
    labels = sector_clearance(clouds_np).astype(np.float64)
    order = np.random.default_rng(args.seed).permutation(len(clouds_np))
    tr, te = order[: int(0.85 * len(order))], order[int(0.85 * len(order)):]
    clouds = torch.from_numpy(clouds_np)
    print(f"latent_probe: {len(clouds_np)} clouds in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    results = []
    for spec in args.policies:
        name, encoder, step = encoder_of(spec)
        x = latents(encoder, clouds).astype(np.float64)
        lin = linear_probe(x[tr], labels[tr], x[te], labels[te])
        mlp = mlp_probe(x[tr].astype(np.float32), labels[tr].astype(np.float32), x[te].astype(np.float32),
                        labels[te].astype(np.float32), seed=args.seed)
        results.append({"policy": name, "source": spec, "step": step, "linear_r2_mean": round(float(lin.mean()), 4),
                        "mlp_r2_mean": round(float(mlp.mean()), 4),
                        "linear_r2_per_sector": [round(float(v), 3) for v in lin],
                        "mlp_r2_per_sector": [round(float(v), 3) for v in mlp],
                        "latent_std_mean": round(float(x.std(0).mean()), 4)})
        print(json.dumps(results[-1]), flush=True)
    out = {"task": "5-sector free distance (clipped 4 m) from the frozen 50-d latent of one Square-World cloud",
           "clouds": len(clouds_np), "held_out": len(te), "seed": args.seed, "results": results}
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    from bevnav.cli import run_tool

    sys.exit(run_tool(main))
