"""Why does a policy that crosses clutter fail BARN? (issue #40, session 36)

The shipped Square-World policy solves 63 of 100 held-out procedural clutter fields but none of
BARN's worlds. Its BARN trajectories cross the field and then circle at its far edge: beyond
BARN's field there is nothing to see, and a Square-World policy has never seen an empty cloud
(its worlds are walled within the camera's 10 m). This probe plays BARN worlds as they are and
with a wall behind the goal (a 2 m wall across the corridor 1.5 m past the goal, the way the
procedural clutter family closes its corridors), the same start, goal and field, 1,000 steps,
the footprint collision model:

    .venv/bin/python experiments/barn_open_space.py --pretrained --worlds 0-199:4 --json OUT.json

Answer: docs/experiments.md, "Procedural worlds against BARN".
"""

from __future__ import annotations

import argparse
import json
import pathlib

from bevnav.evaluate import open_any_policy
from bevnav.sim.barn import barn_scenario_dict
from bevnav.sim.scenario import scenario_from_dict
from bevnav.worldsets import BARN_STEPS, play_once


def barn_world(i: int, wall_behind_goal: bool):
    """BARN world ``i`` as a scenario, with a wall across the corridor past the goal if asked."""
    tables = barn_scenario_dict(f"barn:{i}")
    if wall_behind_goal:
        (gx, gy) = tables["spawn"]["goals"][0]
        tables["wall"] = [{"x1": gx - 3.0, "y1": gy + 1.5, "x2": gx + 3.0, "y2": gy + 1.5, "thickness": 0.15,
                           "height": 2.0}]
    return scenario_from_dict(tables, f"barn:{i}", pathlib.Path(f"barn-{i}"))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("policy", nargs="?", help="policy.pt (or --pretrained)")
    p.add_argument("--pretrained", action="store_true")
    p.add_argument("--worlds", default="0-199:4", help="FIRST-LAST:STEP (default 0-199:4, 50 worlds)")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    if args.pretrained:
        from bevnav.pretrained import pretrained_path

        args.policy = pretrained_path()
    span, _, step = args.worlds.partition(":")
    lo, _, hi = span.partition("-")
    ids = list(range(int(lo), int(hi) + 1, int(step or 1)))
    policy = open_any_policy(args.policy)
    out = {"policy": str(args.policy), "worlds": ids, "collision": "footprint", "max_steps": BARN_STEPS}
    for walled in (False, True):
        rows = []
        for i in ids:
            spec = policy.env.for_evaluation(world=barn_world(i, walled), max_steps=BARN_STEPS, collision="footprint")
            e = play_once(policy, spec)
            rows.append({"world": i, "success": e.success, "collision": e.collision, "timeout": e.timeout})
        key = "walled" if walled else "as_is"
        out[key] = {"sr": sum(r["success"] for r in rows) / len(rows),
                    "collision_rate": sum(r["collision"] for r in rows) / len(rows), "per_world": rows}
        print(key, json.dumps({k: v for k, v in out[key].items() if k != "per_world"}), flush=True)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
