"""Which points does a point-cloud policy need? Evaluate it with part of each cloud cut away.

A policy trained in Square-World (inner walls 1 m high, outer walls 2 m) meets 2.8 m walls in
Lobby-World, and its points lie farther there. This runs the fixed evaluation episodes of
`bevnav eval` with the points above ``--z-max`` and/or farther than ``--range`` (horizontal
distance from base_link) replaced by the padding (0, 0, 0), which every point encoder ignores;
the env, the episodes and the policy are otherwise unchanged. Without a cut it gives
`bevnav eval`'s SR on the same set.

    python experiments/cloud_cut_probe.py artifacts/runs/reproduce/sac-p-s0/policy.pt --world lobby --z-max 1.05

(`make policies` first: the reproduce runs' policies live on the `policies` branch.)

One JSON line per run: the cut, SR, collision and timeout rates. About 3-4 min for 100 lobby
episodes of sac-p on one core.
"""

from __future__ import annotations

import argparse
import json
import sys

import torch

from bevnav.errors import BevnavError
from bevnav.evaluate import run_episodes, summarize_with_ci
from bevnav.rl.acting import agent_policy
from bevnav.reproduce import ReproduceConfig
from bevnav.runs import load_policy

TABLES = ReproduceConfig()  # the tables' evaluation settings: the same episode set as bevnav reproduce


def cut(points: torch.Tensor, z_max: float | None, max_range: float | None) -> torch.Tensor:
    """``points (B, N, 3)`` with the points above ``z_max`` or beyond ``max_range`` set to (0, 0, 0)."""
    keep = torch.ones(points.shape[:2], dtype=torch.bool, device=points.device)
    if z_max is not None:
        keep &= points[..., 2] <= z_max
    if max_range is not None:
        keep &= points[..., :2].norm(dim=-1) <= max_range
    return points * keep.unsqueeze(-1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy", help="a policy.pt (or checkpoint) of a point-cloud method")
    ap.add_argument("--world", default="lobby")
    ap.add_argument("--pedestrians", type=int, default=0)
    ap.add_argument("--z-max", type=float, default=None, help="drop points above this height (m)")
    ap.add_argument("--range", type=float, default=None, dest="max_range",
                    help="drop points farther than this, horizontally (m)")
    ap.add_argument("--collision", default="disc", choices=["disc", "footprint"])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0, help="episode set seed (default 0, the tables')")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    try:
        agent, cfg = load_policy(args.policy)
    except BevnavError as exc:  # names the file and what is wrong with it
        raise SystemExit(f"cloud_cut_probe: {exc}") from None
    if cfg.sac.encoder == "depth":
        raise SystemExit(f"cloud_cut_probe: {args.policy}: a depth-image policy ({cfg.method}), no cloud to cut")
    act = agent_policy(agent)

    def policy(obs):
        return act({**obs, "points": cut(obs["points"], args.z_max, args.max_range)})

    with torch.inference_mode():
        spec = cfg.env.for_evaluation(world=args.world, pedestrians=args.pedestrians,
                                      max_steps=TABLES.eval_max_steps, collision=args.collision)
        eps = run_episodes(policy, spec, episodes=args.episodes, seed=args.seed, num_envs=TABLES.eval_envs)
    m = summarize_with_ci(eps, seed=args.seed)
    print(json.dumps({"policy": args.policy, "method": cfg.method, "world": args.world,
                      "pedestrians": args.pedestrians, "z_max": args.z_max, "range": args.max_range,
                      "collision": args.collision, "episodes": args.episodes, "sr": m["sr"],
                      "sr_ci": m["sr_ci"], "collision_rate": m["collision_rate"],
                      "timeout_rate": m["timeout_rate"]}))
    return 0


if __name__ == "__main__":
    from bevnav.cli import run_tool

    sys.exit(run_tool(main))
