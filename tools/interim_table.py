"""A paper table's settings for unfinished runs: each run's current policy and the scripted floor
on the fixed episode sets, as a Markdown table for the README. Table 1 (default): square and
lobby, no pedestrians; ``--table table2``: lobby with 5, 10, 15 and 20 pedestrians.

    python tools/interim_table.py runs/bevnav-flat-square-s0 runs/sac-b-flat-square-s0 \\
        --episodes 100 --out docs/results/interim
    python tools/interim_table.py runs/bevnav-flat-square-s0@150000 --only square   # a kept policy
    python tools/interim_table.py runs/sac-b-flat-square-s0 --table table2
    python tools/interim_table.py runs/bevnav-flat-square-s0@150000 --collision footprint   # the P3-DX rectangle

Each evaluation is ``bevnav eval RUN/policy.pt --world W --episodes N --seed 0`` (deterministic,
scored with the paper's eq. 1); ``RUN@STEP`` evaluates ``RUN/policies/step_STEP.pt``, the policy
kept at that training evaluation (so runs can be compared at equal steps). Its JSON and
trajectory plot go to ``--out`` as ``<run>[@STEP]-<setting>.json/png`` (setting: the world, with
``-pN`` for N pedestrians). The goal-seeker (``bevnav
eval --scripted``) row is the SR of driving straight at the goal; its JSON is reused when ``--out``
already holds one of the same episode count. This is not `bevnav reproduce` (one seed,
unfinished runs); the table says so.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import tomllib

TABLES = ("table1", "table2")


def settings(table: str) -> list[tuple[str, int]]:
    """(world, pedestrians) of every row of the paper's table, in the table's order."""
    from bevnav.reproduce import get_table

    return list(dict.fromkeys((row.world, row.pedestrians) for row in get_table(table).rows))


def stem(world: str, pedestrians: int) -> str:
    return world if pedestrians == 0 else f"{world}-p{pedestrians}"


def evaluate(name: str, checkpoint: str, world: str, pedestrians: int, episodes: int, out: pathlib.Path,
             reuse: bool = False, collision: str = "disc") -> dict:
    from bevnav.analysis.figures import plot_trajectories
    from bevnav.evaluate import evaluate_policy

    path = out / f"{name}-{stem(world, pedestrians)}{'' if collision == 'disc' else '-' + collision}.json"
    if reuse and path.exists():
        from bevnav.reproduce.runner import ReproduceConfig, same_episode_set

        report = json.loads(path.read_text())
        needs = {"sr", "sr_ci", "velocity", "spl", "reward", "collision_rate"} | (
            {"pedestrian_collision_rate"} if pedestrians else set())  # what line() reads
        # evaluate_policy's defaults (10 envs, 500 steps) are ReproduceConfig's
        same_set = same_episode_set(report, ReproduceConfig(episodes=episodes, episode_seed=0, collision=collision))
        if same_set and needs <= set(report["metrics"]):
            return report
    report, eps, _, cfg = evaluate_policy(checkpoint, world=world, pedestrians=pedestrians, episodes=episodes,
                                          seed=0, progress=True, collision=collision)
    path.write_text(json.dumps(report, indent=1) + "\n")
    where = f"{world}" + (f" with {pedestrians} pedestrians" if pedestrians else "")
    plot_trajectories(eps, world, path.with_suffix(".png"),
                      title=f"{name} in {where} (step {report['policy_step']}): SR {report['metrics']['sr']:.2f}")
    return report


def paper_row(table: str, method: str, world: str, pedestrians: int) -> str:
    from bevnav.reproduce import get_table

    for row in get_table(table).rows:
        if (row.method == method and row.world == world and row.pedestrians == pedestrians and row.k is None
                and row.in_paper):
            p = row.paper
            return f"{p['sr']:.2f} / {p['velocity']:.2f} / {p['spl']:.2f} / {p['reward']:.1f}"
    return "–"


def line(name: str, world: str, report: dict, paper: str) -> str:
    m = report["metrics"]
    lo, hi = m["sr_ci"]
    vel = "–" if m["velocity"] is None else f"{m['velocity']:.2f}"
    step = report["policy_step"] or "–"
    collisions = f"{m['collision_rate']:.2f}"
    if report.get("pedestrians"):  # and how many of them were with a pedestrian
        collisions += f" ({m['pedestrian_collision_rate']:.2f})"
    return (f"| {name} | {world} | {step} | {m['sr']:.2f} [{lo:.2f}, {hi:.2f}] | {vel} | {m['spl']:.2f} | "
            f"{m['reward']:.1f} | {collisions} | {paper} |")


def resolve(spec: str) -> tuple[str, str, pathlib.Path]:
    """``RUN`` or ``RUN@STEP`` -> (row name, checkpoint path, run directory); exits with one line if missing."""
    from bevnav.errors import BevnavError
    from bevnav.runs import resolve_policy

    try:
        run, step, path = resolve_policy(spec)
    except BevnavError as exc:
        raise SystemExit(f"interim_table: {exc}") from None
    return (run.name if step is None else f"{run.name}@{step}"), str(path), run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="run directories (their policy.pt is evaluated), or RUN@STEP "
                                            "for the policy kept at that step (RUN/policies/step_STEP.pt)")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--table", default="table1", choices=TABLES)
    ap.add_argument("--only", nargs="+", metavar="SETTING", help="only these settings, e.g. square or lobby-p10")
    ap.add_argument("--out", default="docs/results/interim")
    ap.add_argument("--collision", default="disc", choices=("disc", "footprint"),
                    help="collision model of every evaluation (default: the 0.3 m disc the runs trained with; "
                         "footprint: the P3-DX rectangle); files get a -footprint suffix")
    args = ap.parse_args()
    todo = [s for s in settings(args.table) if not args.only or stem(*s) in args.only]
    if not todo:
        raise SystemExit(f"interim_table: --only {' '.join(args.only)} matches no setting of {args.table} "
                         f"({', '.join(stem(*s) for s in settings(args.table))})")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lines = ["| policy | setting | env steps | SR [95% CI] | velocity (m/s) | SPL | reward | collisions (with pedestrians) "
             "| paper SR / velocity / SPL / reward |", "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | --- |"]
    for spec in args.runs:
        name, checkpoint, run = resolve(spec)
        method = tomllib.loads((run / "config.toml").read_text())["method"]
        for world, peds in todo:
            lines.append(line(name, stem(world, peds),
                              evaluate(name, checkpoint, world, peds, args.episodes, out, collision=args.collision),
                              paper_row(args.table, method, world, peds)))
    from bevnav.evaluate import SCRIPTED

    for world, peds in todo:
        lines.append(line(f"{SCRIPTED} (scripted floor)", stem(world, peds),
                          evaluate(SCRIPTED, SCRIPTED, world, peds, args.episodes, out, reuse=True,
                                   collision=args.collision), "–"))
    print("\n".join(lines))


if __name__ == "__main__":
    from bevnav.cli import run_tool

    sys.exit(run_tool(main))
