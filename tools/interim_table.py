"""Table 1's settings for unfinished runs: each run's current policy and the scripted floor on
the fixed episode sets (square and lobby, no pedestrians), as a Markdown table for the README.

    python tools/interim_table.py runs/bevnav-flat-square-s0 runs/sac-b-flat-square-s0 \
        --episodes 100 --out docs/results/interim

Each evaluation is ``bevnav eval RUN/policy.pt --world W --episodes N --seed 0`` (deterministic,
scored with the paper's eq. 1); its JSON and trajectory plot go to ``--out`` as
``<run>-<world>.json/png``. The goal-seeker (``bevnav eval --scripted``) row is the SR of driving
straight at the goal. This is not `bevnav reproduce` (one seed, unfinished runs); the table says so.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import tomllib

WORLDS = ("square", "lobby")


def evaluate(name: str, checkpoint: str, world: str, episodes: int, out: pathlib.Path) -> dict:
    from bevnav.evaluate import evaluate_policy, plot_trajectories

    report, eps, _, cfg = evaluate_policy(checkpoint, world=world, episodes=episodes, seed=0, progress=True)
    (out / f"{name}-{world}.json").write_text(json.dumps(report, indent=1) + "\n")
    plot_trajectories(eps, world, out / f"{name}-{world}.png",
                      title=f"{name} in {world} (step {report['policy_step']}): SR {report['metrics']['sr']:.2f}")
    return report


def paper_row(method: str, world: str) -> str:
    from bevnav.reproduce import get_table

    for row in get_table("table1").rows:
        if row.method == method and row.world == world:
            p = row.paper
            return f"{p['sr']:.2f} / {p['velocity']:.2f} / {p['spl']:.2f} / {p['reward']:.1f}"
    return "–"


def line(name: str, world: str, report: dict, paper: str) -> str:
    m = report["metrics"]
    lo, hi = m["sr_ci"]
    vel = "–" if m["velocity"] is None else f"{m['velocity']:.2f}"
    step = report["policy_step"] or "–"
    return (f"| {name} | {world} | {step} | {m['sr']:.2f} [{lo:.2f}, {hi:.2f}] | {vel} | {m['spl']:.2f} | "
            f"{m['reward']:.1f} | {m['collision_rate']:.2f} | {paper} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="run directories (their policy.pt is evaluated)")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--out", default="docs/results/interim")
    args = ap.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lines = ["| policy | world | env steps | SR [95% CI] | velocity (m/s) | SPL | reward | collisions "
             "| paper SR / velocity / SPL / reward |", "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | --- |"]
    for run in map(pathlib.Path, args.runs):
        method = tomllib.loads((run / "config.toml").read_text())["method"]
        for world in WORLDS:
            lines.append(line(run.name, world, evaluate(run.name, str(run / "policy.pt"), world, args.episodes, out),
                              paper_row(method, world)))
    from bevnav.evaluate import SCRIPTED

    for world in WORLDS:
        lines.append(line(f"{SCRIPTED} (scripted floor)", world,
                          evaluate(SCRIPTED, SCRIPTED, world, args.episodes, out), "–"))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
