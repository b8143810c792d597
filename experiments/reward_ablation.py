"""Which reward weighting lets SAC learn to face and reach a goal? A small, fast ablation.

An open 12 x 12 m world, start at the origin with a random heading, goal 1.5-2.5 m away in any
direction, 60-step episodes; a tiny sac-b agent (MLPs of 64, batch 32, gamma 0.95, fast
targets: the settings of tests/test_learning.py) trains 6,000 env steps per configuration of
eq. 1's shaping ``vw * (v - |w|) + pw * (d_prev - d)``, then 20 deterministic evaluation
episodes. Each configuration takes about 3 minutes on one core.

    python experiments/reward_ablation.py --seeds 0 --json docs/reward_ablation.json
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import tempfile
import time

WORLD = """
[meta]
name = "goal-any-bearing"
[bounds]
extent = [-6.0, 6.0, -6.0, 6.0]
[spawn]
region = [-2.5, 2.5, -2.5, 2.5]
starts = [[0.0, 0.0, 0.0]]
yaw_range = [-3.14159, 3.14159]
goal_distance = [1.5, 2.5]
clearance = 0.0
"""

#: (velocity weight, progress weight): the paper, the official code, no speed term, ours
CONFIGS = [(1.0, 1.0), (0.5, 1.0), (0.0, 1.0), (0.5, 10.0)]


def run(vw: float, pw: float, seed: int, steps: int, tmp: pathlib.Path) -> dict:
    from bevnav.train import evaluate_agent, train
    from bevnav.runs import load_policy, make_config

    world = tmp / "world.toml"
    world.write_text(WORLD)
    out = tmp / f"vw{vw}-pw{pw}-s{seed}"
    cfg = make_config("sac-b", "cpu", world=str(world), steps=steps, seed=seed, warmup=400, num_envs=4,
                      updates_per_step=1.0, eval_every=10**9, eval_episodes=20, checkpoint_every=10**9,
                      save_buffer=False, buffer_size=20_000, max_steps=60, velocity_weight=vw, progress_weight=pw,
                      threads=1, out=str(out),
                      sac_overrides={"hidden_dim": 64, "tau": 0.05, "encoder_tau": 0.05, "target_update_every": 1,
                                     "actor_update_every": 1, "gamma": 0.95, "batch_size": 32})
    t0 = time.time()
    train(cfg, progress=False)
    agent, _ = load_policy(out / "policy.pt")
    m = evaluate_agent(agent, cfg, "cpu", episodes=20)
    return {"velocity_weight": vw, "progress_weight": pw, "seed": seed, "steps": steps, "sr": m["sr"],
            "timeout_rate": m["timeout_rate"], "spl": m["spl"], "wall_s": round(time.time() - t0, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--configs", default=None, help="VW:PW,... (default: paper, official, no speed term, ours)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    configs = CONFIGS if not args.configs else [tuple(map(float, c.split(":"))) for c in args.configs.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            for vw, pw in configs:
                rows.append(run(vw, pw, seed, args.steps, pathlib.Path(tmp)))
                print(json.dumps(rows[-1]), flush=True)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({"experiment": "reward_ablation", "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    from bevnav.cli import run_tool

    sys.exit(run_tool(main))
