"""Does the BEV latent keep where obstacles are? A supervised probe of the pooling choice.

Data: Square-World observations from 8 envs driven by uniform random actions (700 steps, so
5,600 clouds). Label per cloud: the free distance (clipped at 4 m) in each of 5 equal bearing
sectors across the camera's 85 deg, from the cloud's own points 0.05-0.5 m high: what a
navigation critic must read off the latent to know which way is clear. Model: the ``cpu``
preset SparseDenseBEV, the RL head (Linear to 50, LayerNorm, tanh) and an MLP of 256; 1,500
Adam steps at batch 64, lr 1e-3; R^2 on a held-out 15 %. Pooling variants:

- ``max``: the paper's global max pool (eq. 2);
- ``coord``: two coordinate channels appended to f_bev, a 1x1 conv, then the max pool (CoordConv);
- ``flatten``: the whole f_bev map, as the CURL / SAC-AE pixel encoders do (``--pool flatten``).

About 90 s per variant on one core.

    python experiments/pool_probe.py --json docs/pool_probe.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np
import torch
from torch import nn

SECTORS = 5
HALF_FOV = math.radians(42.6)
CLIP = 4.0


def collect(steps: int, num_envs: int, seed: int) -> np.ndarray:
    """Clouds ``(steps * num_envs, N, 3)`` seen while driving uniformly random actions."""
    from bevnav.envs import make_vec_env

    env = make_vec_env("square", num_envs=num_envs, seed=seed)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset()
    clouds = []
    for _ in range(steps):
        clouds.append(obs["points"].copy())
        obs, *_ = env.step(rng.uniform(-1.0, 1.0, (num_envs, 2)))
    env.close()
    return np.concatenate(clouds)


def sector_clearance(points: np.ndarray) -> np.ndarray:
    """Free distance per bearing sector ``(B, SECTORS)`` from obstacle-height points."""
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    bearing, dist = np.arctan2(y, x), np.hypot(x, y)
    obstacle = (z > 0.05) & (z < 0.5) & (x > 0)
    edges = np.linspace(-HALF_FOV, HALF_FOV, SECTORS + 1)
    out = np.empty((points.shape[0], SECTORS), np.float32)
    for s in range(SECTORS):
        inside = obstacle & (bearing >= edges[s]) & (bearing < edges[s + 1])
        out[:, s] = np.minimum(np.where(inside, dist, CLIP).min(axis=1), CLIP)
    return out


class Probe(nn.Module):
    def __init__(self, pool: str):
        super().__init__()
        from bevnav.perception import SparseDenseBEV

        self.pool = pool
        self.bev = SparseDenseBEV("cpu", pool="flatten" if pool == "flatten" else "max")
        c = self.bev.config.dense_channels[-1]
        if pool == "coord":
            self.coord = nn.Conv2d(c + 2, c, 1)
        self.head = nn.Sequential(nn.Linear(self.bev.out_dim, 50), nn.LayerNorm(50), nn.Tanh(),
                                  nn.Linear(50, 256), nn.ReLU(), nn.Linear(256, SECTORS))

    def forward(self, points):
        s, bev = self.bev(points, return_bev=True)
        if self.pool == "coord":
            B, _, H, W = bev.shape
            gx = torch.linspace(-1, 1, H).view(1, 1, H, 1).expand(B, 1, H, W)
            gy = torch.linspace(-1, 1, W).view(1, 1, 1, W).expand(B, 1, H, W)
            s = torch.relu(self.coord(torch.cat([bev, gx, gy], 1))).amax(dim=(2, 3))
        return self.head(s)


def fit(pool: str, clouds: torch.Tensor, labels: torch.Tensor, train_idx, test_idx, updates: int, seed: int) -> dict:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = Probe(pool)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    t0 = time.perf_counter()
    for _ in range(updates):
        b = torch.from_numpy(rng.choice(train_idx, 64))
        loss = ((net(clouds[b]) - labels[b]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        test = torch.from_numpy(test_idx)
        pred = torch.cat([net(clouds[test[i:i + 256]]) for i in range(0, len(test), 256)])
        r2 = 1.0 - ((pred - labels[test]) ** 2).mean(0) / labels[test].var(0)
    return {"pool": pool, "r2_per_sector": [round(float(v), 4) for v in r2], "r2_mean": round(float(r2.mean()), 4),
            "final_train_mse": round(loss.item(), 4), "seconds": round(time.perf_counter() - t0, 1)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--pools", nargs="+", default=["max", "coord", "flatten"], choices=["max", "coord", "flatten"])
    p.add_argument("--updates", type=int, default=1500)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="write the results here")
    args = p.parse_args()
    torch.set_num_threads(1)
    clouds_np = collect(700, 8, args.seed)
    labels_np = sector_clearance(clouds_np)
    order = np.random.default_rng(args.seed).permutation(len(clouds_np))
    cut = int(0.85 * len(order))
    clouds, labels = torch.from_numpy(clouds_np), torch.from_numpy(labels_np)
    results = []
    for pool in args.pools:
        results.append(fit(pool, clouds, labels, order[:cut], order[cut:], args.updates, args.seed))
        print(json.dumps(results[-1]), flush=True)
    out = {"task": "regress 5-sector free distance (clipped 4 m) from one Square-World cloud",
           "clouds": len(clouds_np), "label_std": [round(float(v), 3) for v in labels_np.std(0)],
           "updates": args.updates, "batch": 64, "seed": args.seed, "results": results}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
            f.write("\n")


if __name__ == "__main__":
    from bevnav.cli import run_tool

    sys.exit(run_tool(main))
