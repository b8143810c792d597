"""Can a follower that needs no training follow the subgoals through rooms? (issue #40, 2026-12-25)

The goal-seeker (turns to its target and drives, blind to the cloud) and DWA play the 100
held-out rooms worlds with subgoals 1.5 and 3 m ahead, three ways: along the shortest path
(SPL's) with the plain lookahead, the same with the corner rule (the lookahead never passes a
corner the robot cannot see past), and along the guide path (``GridMap.guide_path``, kept 0.3 m
from obstacles where there is room) with the corner rule, today's. What a blind follower reaches
is what the subgoals lead to. About 6 minutes on one core (DWA is most of it).

    python experiments/subgoal_followers.py --json benchmarks/results/subgoal_followers.json

Answer: docs/experiments.md, "Subgoals a follower can follow".
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from bevnav.machine import machine_info
from bevnav.sim import spawn
from bevnav.worldsets import evaluate_worlds

GUIDE = spawn.Spawner.guide


def _shortest(self, boxes, start, goal):  # SPL's path, no grid: the plain lookahead
    return self.grid_with(boxes).path(start[:2], goal[:2]), None


def _shortest_with_corners(self, boxes, start, goal):  # SPL's path, its grid for the corner rule
    grid = self.grid_with(boxes)
    return grid.path(start[:2], goal[:2]), grid


VARIANTS = {"shortest": _shortest, "shortest+corners": _shortest_with_corners, "guide+corners": GUIDE}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", default=None, help="write the results here")
    p.add_argument("--worlds", type=int, default=100, help="held-out rooms worlds 0..N-1 (default 100)")
    args = p.parse_args()
    torch.set_num_threads(1)
    rows = []
    for name, guide in VARIANTS.items():
        spawn.Spawner.guide = guide
        for follower in ("goal-seeker", "dwa"):
            for ahead in (1.5, 3.0):
                t0 = time.time()
                m = evaluate_worlds(follower, "proc:rooms", list(range(args.worlds)), subgoals=ahead)["metrics"]
                rows.append({"path": name, "follower": follower, "subgoals": ahead, "sr": m["sr"], "sr_ci": m["sr_ci"],
                             "collision_rate": m["collision_rate"], "timeout_rate": m["timeout_rate"]})
                print(f"{name:17s} {follower:11s} {ahead:3.1f} m: SR {m['sr']:.2f} collisions {m['collision_rate']:.2f} "
                      f"timeouts {m['timeout_rate']:.2f} ({time.time() - t0:.0f} s)", flush=True)
    spawn.Spawner.guide = GUIDE
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"machine": machine_info(), "worlds": f"proc:rooms held out 0-{args.worlds - 1}",
                       "collision": "footprint", "max_steps": 500, "rows": rows}, f, indent=1)
            f.write("\n")


if __name__ == "__main__":
    main()
