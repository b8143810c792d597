"""Which DWA weights drive best through clutter? (issue #40, session 36)

The DWA baseline's weights were a first choice. Before it meets BARN, a small grid of them
(the disc the arcs are checked with: the robot's 0.3 m, which covers the P3-DX's footprint, or
smaller; the clearance weight) is scored on
procedural clutter fields of the *training* seeds (``proc:clutter:0..N-1``, not the held-out
ones, not BARN), one fixed episode each, BARN's 1,000 steps and the footprint collision model,
as ``bevnav eval --planner dwa --benchmark barn`` runs. The best SR wins, ties by mean time;
it became :class:`bevnav.deploy.dwa.DWAConfig`'s defaults (radius 0.2 m, clearance weight 0.1:
SR 0.15 against 0.0 for the first choice, 0.3 m and 0.4; the best sits at the grid's edge).

    .venv/bin/python experiments/dwa_tuning.py --worlds 20 --json benchmarks/results/dwa_tuning.json

Answer: docs/experiments.md, "Procedural worlds against BARN".
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import time

from bevnav.deploy.dwa import DWAConfig, DWAPlanner
from bevnav.evaluate import PlannerAgent, run_episodes
from bevnav.rl.acting import agent_policy
from bevnav.task import EnvSpec

GRID = {"radius": [0.3, 0.24, 0.2], "clearance_weight": [0.4, 0.1]}  # 6 configs: ~10 min on one core


def score(cfg: DWAConfig, worlds: int) -> dict:
    act = agent_policy(PlannerAgent(DWAPlanner(cfg)))
    outcomes = []
    for seed in range(worlds):
        spec = EnvSpec(world=f"proc:clutter:{seed}", collision="footprint", max_steps=1000)
        (e,) = run_episodes(act, spec, episodes=1, seed=0, num_envs=1)
        outcomes.append((e.success, e.collision, e.time))
    wins = [t for ok, _, t in outcomes if ok]
    return {"sr": len(wins) / worlds, "collision_rate": sum(c for _, c, _ in outcomes) / worlds,
            "mean_time_s": sum(wins) / len(wins) if wins else None}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--worlds", type=int, default=20, help="training seeds proc:clutter:0..N-1 (default 20)")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    rows = []
    for values in itertools.product(*GRID.values()):
        cfg = dataclasses.replace(DWAConfig(), **dict(zip(GRID, values)))
        t0 = time.perf_counter()
        row = {**dict(zip(GRID, values)), **score(cfg, args.worlds), "wall_s": round(time.perf_counter() - t0, 1)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    best = max(rows, key=lambda r: (r["sr"], -(r["mean_time_s"] or 1e9)))
    print("best:", json.dumps(best))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"worlds": f"proc:clutter:0..{args.worlds - 1}", "collision": "footprint", "max_steps": 1000,
                       "grid": GRID, "rows": rows, "best": best}, f, indent=1)


if __name__ == "__main__":
    main()
