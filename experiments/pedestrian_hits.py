"""Where the crowds hit the robot, and whether the policy had seen the pedestrian coming.

Pools the pedestrian collisions of every configuration's evaluations in Table 2's crowds
(``lobby-p5..20``, one collision model) over its seeds and splits them two ways:

- where on the robot the contact lay (``collision_bearing`` from the heading): front, inside the
  sensor's horizontal field of view; side, out to 135 deg; rear, beyond;
- when an observation the policy acted on last had that pedestrian in its cloud
  (``collision_pedestrian_steps_since_seen``, evaluations since 2026-12-18): never in the
  episode, in the last one (the colliding action's), 2-10 steps (up to 1 s) before, earlier.
  Collisions of older evaluations count as "not recorded".

    python experiments/pedestrian_hits.py runs/reproduce [--collision footprint disc] [--json out.json] [--plot out.png]

One Markdown table per collision model; ``--plot``: the "last seen" split as stacked bars, a
panel per collision model.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import re
import sys
from collections import Counter, defaultdict

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from bevnav.reproduce.endings import episode_ending, seen_bucket  # noqa: E402
from bevnav.sim.sensors import get_sensor  # noqa: E402

CROWDS = (5, 10, 15, 20)
WHERE = ("front", "side", "rear")
WHEN = ("never", "last view", "2-10 steps", "> 10 steps", "not recorded")


def where(bearing: float, half_fov: float) -> str:
    """front / side / rear of a contact ``bearing`` degrees from the heading."""
    b = abs(bearing)
    return "front" if b <= half_fov else "side" if b <= 135.0 else "rear"


def when(episode: dict) -> str:
    """One of :data:`WHEN` for a pedestrian collision."""
    bucket = seen_bucket(episode)
    if bucket is None:
        return "not recorded"
    if bucket != "earlier":
        return {"never": "never", "last": "last view"}[bucket]
    return "2-10 steps" if episode["collision_pedestrian_steps_since_seen"] <= 10 else "> 10 steps"


def pedestrian_hits(runs_dir: pathlib.Path, collision: str) -> dict[str, dict]:
    """Per configuration (a run's name without its ``-sN``): seeds, episodes and the counts of
    :data:`WHERE` and :data:`WHEN` over its pedestrian collisions in the crowds."""
    suffix = "-footprint" if collision == "footprint" else ""
    out: dict[str, dict] = defaultdict(lambda: {"seeds": set(), "episodes": 0, "hits": 0, "where": Counter(),
                                                "when": Counter()})
    for run in sorted(p for p in runs_dir.iterdir() if p.is_dir()):
        m = re.fullmatch(r"(.+)-s(\d+)", run.name)
        if not m:
            continue
        for n in CROWDS:
            path = run / "eval" / f"lobby-p{n}{suffix}.json"
            if not path.exists():
                continue
            report = json.loads(path.read_text())
            half_fov = math.degrees(get_sensor(report.get("sensor", "d435")).hfov) / 2
            row = out[m.group(1)]
            row["seeds"].add(int(m.group(2)))
            row["episodes"] += len(report["episodes"])
            for e in report["episodes"]:
                if episode_ending(e) == "pedestrian":
                    row["hits"] += 1
                    row["where"][where(e["collision_bearing"], half_fov)] += 1
                    row["when"][when(e)] += 1
    return {k: {**v, "seeds": sorted(v["seeds"])} for k, v in sorted(out.items())}


def pooled(rows: dict[str, dict]) -> dict:
    """All configurations' counts together; ``runs``: how many runs (configuration and seed)."""
    return {"runs": sum(len(r["seeds"]) for r in rows.values()), "episodes": sum(r["episodes"] for r in rows.values()),
            "hits": sum(r["hits"] for r in rows.values()),
            "where": sum((Counter(r["where"]) for r in rows.values()), Counter()),
            "when": sum((Counter(r["when"]) for r in rows.values()), Counter())}


def markdown(rows: dict[str, dict]) -> str:
    """One line per configuration (counts), then a line of all of them pooled, as shares of
    their pedestrian collisions."""
    lines = ["| configuration | seeds | episodes | pedestrian collisions | front / side / rear | last seen: never / "
             "last view / 2-10 steps / > 10 steps / not recorded |", "| --- | ---: | ---: | ---: | --- | --- |"]
    for name, r in rows.items():
        lines.append(f"| {name} | {len(r['seeds'])} | {r['episodes']} | {r['hits']} | "
                     + " / ".join(str(r["where"][w]) for w in WHERE) + " | "
                     + " / ".join(str(r["when"][w]) for w in WHEN) + " |")
    a = pooled(rows)
    if a["hits"]:
        share = lambda counts, keys: " / ".join(f"{counts[k] / a['hits']:.2f}" for k in keys)
        lines.append(f"| all {len(rows)} configurations, shares | {a['runs']} runs | {a['episodes']} | {a['hits']} | "
                     f"{share(a['where'], WHERE)} | {share(a['when'], WHEN)} |")
    return "\n".join(lines)


WHEN_COLOURS = {"never": "tab:red", "last view": "tab:purple", "2-10 steps": "tab:blue", "> 10 steps": "tab:cyan",
                "not recorded": "0.7"}


def plot(by_model: dict[str, dict[str, dict]], out: str) -> pathlib.Path:
    """Per collision model, per configuration: the shares of its pedestrian collisions by
    :data:`WHEN`."""
    from bevnav.report import plot_endings

    panels = {f"Table 2's crowds, {model}": [(name, {w: r["when"][w] / r["hits"] for w in WHEN})
                                            for name, r in rows.items() if r["hits"]]
              for model, rows in by_model.items()}
    titles = {"never": "never seen", "last view": "in the last view", "2-10 steps": "last seen 2-10 steps (<= 1 s) before",
              "> 10 steps": "last seen > 1 s before", "not recorded": "not recorded"}
    used = tuple(w for w in WHEN if any(r["when"][w] for rows in by_model.values() for r in rows.values()))
    return plot_endings(panels, used, titles, out, colours=WHEN_COLOURS, xlabel="share of pedestrian collisions",
                        title="when each policy last had the pedestrian it hit in its cloud")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="?", default="runs/reproduce", help="a bevnav reproduce --out (default runs/reproduce)")
    ap.add_argument("--collision", nargs="+", choices=("footprint", "disc"), default=["footprint", "disc"],
                    help="the collision models whose evaluations to count (default both)")
    ap.add_argument("--json", default=None, help="also write the counts here")
    ap.add_argument("--plot", default=None, help="also draw the 'last seen' split here (PNG)")
    args = ap.parse_args()
    runs = pathlib.Path(args.runs)
    if not runs.is_dir():
        sys.exit(f"pedestrian_hits: {runs}: no such directory")
    by_model = {model: pedestrian_hits(runs, model) for model in args.collision}
    if not any(by_model.values()):
        sys.exit(f"pedestrian_hits: {runs}: no crowd evaluations (<run>/eval/lobby-pN*.json)")
    for model, rows in by_model.items():
        print(f"\n{model}:\n\n{markdown(rows)}")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(by_model, indent=1) + "\n")
        print("wrote", args.json)
    if args.plot:
        print("wrote", plot(by_model, args.plot))


if __name__ == "__main__":
    main()
