"""Can a follower that needs no training follow the subgoals through rooms? (issue #40, 2026-12-25)

The goal-seeker (turns to its target and drives, blind to the cloud) and DWA play the 100
held-out rooms worlds with subgoals 1.5 and 3 m ahead, three ways: along the shortest path
(SPL's) with the plain lookahead, the same with the corner rule (the lookahead never passes a
corner the robot cannot see past), and along the guide path (``GridMap.guide_path``, kept 0.3 m
from obstacles where there is room) with the corner rule, today's. What a blind follower reaches
is what the subgoals lead to. About 6 minutes on one core (DWA is most of it).

    python experiments/subgoal_followers.py --json benchmarks/results/subgoal_followers.json
    python experiments/subgoal_followers.py --plot docs/procedural/subgoal_paths.png   # one world, both ways

Answer: docs/experiments.md, "Subgoals a follower can follow".
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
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


def _episode(world: str, ahead: float):
    """The goal-seeker's one episode of ``world`` with subgoals: (the path it was given, its trajectory, outcome)."""
    from bevnav.deploy.policy import GoalSeeker
    from bevnav.envs import make_env

    env = make_env(world, subgoals=ahead, collision="footprint")
    obs, _ = env.reset(seed=0)
    path, seeker, info = env.world.paths[0].copy(), GoalSeeker(), {}
    for _ in range(500):
        obs, _, term, trunc, info = env.step(seeker(obs["points"], obs["goal"], obs["prev_action"]))
        if term or trunc:
            break
    outcome = "success" if info["is_success"] else "collision" if info["collision"] else "timeout"
    return path, np.asarray(env.core.trajectories[0]), outcome


def plot(world: str, png: str, ahead: float = 1.5) -> None:
    """Two panels of ``world``: the goal-seeker along the shortest path with the plain lookahead,
    and along the guide path with the corner rule."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    from bevnav.analysis.figures import save_png
    from bevnav.sim.scenario import load_scenario

    sc = load_scenario(world)
    fig, axes = plt.subplots(1, 2, figsize=(10, 5.2))
    for ax, (name, title) in zip(axes, [("shortest", "shortest path, plain lookahead"),
                                        ("guide+corners", "guide path, corner rule (today)")]):
        spawn.Spawner.guide = VARIANTS[name]
        path, traj, outcome = _episode(world, ahead)
        for b in sc.boxes:
            c, s_ = math.cos(b[2]), math.sin(b[2])
            ax.add_patch(Polygon([(b[0] + c * dx * b[3] - s_ * dy * b[4], b[1] + s_ * dx * b[3] + c * dy * b[4])
                                  for dx, dy in ((-1, -1), (1, -1), (1, 1), (-1, 1))], color="0.35"))
        ax.plot(path[:, 0], path[:, 1], "--", color="tab:blue", lw=1.2, label="path handed to the follower")
        ax.plot(traj[:, 0], traj[:, 1], color={"success": "tab:green"}.get(outcome, "tab:red"), lw=1.5,
                label=f"goal-seeker: {outcome}")
        ax.plot(*path[0], "o", color="k", ms=4)
        ax.plot(*path[-1], "*", color="gold", mec="k", ms=11)
        ax.set(xlim=sc.extent[:2], ylim=sc.extent[2:], aspect="equal", title=f"{title}, lookahead {ahead:g} m")
        ax.legend(loc="lower right", fontsize=8)
    spawn.Spawner.guide = GUIDE
    fig.suptitle(f"{world}: a blind follower handed subgoals", fontsize=10)
    fig.tight_layout()
    save_png(fig, png, dpi=90)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", default=None, help="write the results here")
    p.add_argument("--worlds", type=int, default=100, help="held-out rooms worlds 0..N-1 (default 100)")
    p.add_argument("--plot", metavar="PNG", default=None,
                   help="draw one world's episode both ways (proc:rooms:1000000) and stop")
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.plot:
        plot("proc:rooms:1000000", args.plot)
        return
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
