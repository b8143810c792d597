"""How many of the trained policies solve each episode of a table's fixed episode set.

    python experiments/episode_difficulty.py --setting square-p0 --collision footprint
    python experiments/episode_difficulty.py --setting lobby-p0 --runs runs/reproduce --json out.json

Reads every run's evaluation JSON of one setting (``<runs>/<run>/eval/<setting>[-footprint].json``,
as ``bevnav reproduce`` writes them; the scripted goal-seeker is left out) and counts, per
episode, the policies that reached the goal. An episode no policy solves is a candidate for
an impossible one (a goal the planner reaches but the robot cannot, a start in a trap); one
every policy solves says nothing about the methods. Prints the histogram and the episodes no
policy solved, with each policy's outcome there.
"""

from __future__ import annotations

import argparse
import collections
import json
import pathlib
import sys

from bevnav.reproduce.cache import eval_paths


def load_outcomes(runs: pathlib.Path, setting: str, collision: str) -> dict[str, list[dict]]:
    """Run name -> its episodes (the evaluation JSON's ``episodes``), for every run that has
    evaluated ``setting``; all on the same episode set (checked: seed, version and count)."""
    world, _, peds = setting.rpartition("-p")  # Row.setting's form, e.g. lobby-p10
    outcomes, episode_set = {}, None
    if not world or not peds.isdigit():
        return outcomes
    for run_dir in sorted(d for d in runs.iterdir() if d.is_dir()) if runs.is_dir() else []:
        path, _ = eval_paths(run_dir, world, int(peds), collision)
        run = run_dir.name
        if run == "goal-seeker" or not path.exists():
            continue
        d = json.loads(path.read_text())
        this = (d["episodes_seed"], d.get("episode_set_version"), d["num_episodes"])
        if episode_set is not None and this != episode_set:
            raise SystemExit(f"{path}: episode set {this} is not the others' {episode_set}")
        episode_set = this
        outcomes[run] = d["episodes"]
    return outcomes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", default="runs/reproduce", help="bevnav reproduce's --out (default: %(default)s)")
    ap.add_argument("--setting", default="square-p0", help="WORLD-pPEDESTRIANS (default: %(default)s)")
    ap.add_argument("--collision", default="disc", choices=("disc", "footprint"))
    ap.add_argument("--json", default=None, help="also write the counts here")
    args = ap.parse_args(argv)
    outcomes = load_outcomes(pathlib.Path(args.runs), args.setting, args.collision)
    if not outcomes:
        print(f"episode_difficulty: no evaluation of {args.setting} ({args.collision}) under {args.runs}",
              file=sys.stderr)
        return 1
    n = len(next(iter(outcomes.values())))
    solved_by = [sum(bool(eps[i]["success"]) for eps in outcomes.values()) for i in range(n)]
    histogram = dict(sorted(collections.Counter(solved_by).items()))
    never = [i for i, k in enumerate(solved_by) if k == 0]
    print(f"{args.setting}, {args.collision}: {n} episodes, {len(outcomes)} policies ({', '.join(outcomes)})")
    print("solved by k policies: " + ", ".join(f"k={k}: {c}" for k, c in histogram.items()))
    first = next(iter(outcomes.values()))
    for i in never:
        how = ", ".join(f"{run} {'collision' if eps[i]['collision'] else 'timeout'}" for run, eps in outcomes.items())
        print(f"  episode {i} solved by none (shortest path {first[i]['optimal_path_length']:.1f} m): {how}")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({
            "setting": args.setting, "collision": args.collision, "policies": list(outcomes),
            "solved_by": solved_by, "histogram": histogram, "never_solved": never}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    from bevnav.cli import run_tool

    sys.exit(run_tool(main))
