"""Does a policy trained on procedural worlds drive through BARN's clutter? (issue #40, session 36)

Reads the evaluations under ``benchmarks/results/proc_worlds/NAME/`` (or the folder NAME) and
prints one Markdown table (BARN worlds 0-199, 100 held-out procedural worlds of each set,
Tables 1-2's settings) and the paired comparisons of every policy with the first on the same
worlds and episodes.
Each NAME folder was written by these commands (POLICY a ``policy.pt``, ``--pretrained`` or
``--planner dwa``):

    bevnav eval POLICY --benchmark barn --worlds 0-199 --json NAME/barn.json
    bevnav eval POLICY --benchmark barn --worlds 0-199 --stochastic --json NAME/barn-stochastic.json
    bevnav eval POLICY --benchmark proc:clutter --worlds 0-99 --json NAME/proc-clutter.json
    bevnav eval POLICY --benchmark proc:field --worlds 0-99 --json NAME/proc-field.json
    bevnav eval POLICY --benchmark proc:field --worlds 0-99 --max-steps 1000 --json NAME/proc-field-1000.json
    bevnav eval POLICY --benchmark proc:field --worlds 0-99 --subgoals 1.5 --json NAME/proc-field-sub15.json
    bevnav eval POLICY --benchmark proc:mix --worlds 0-99 --json NAME/proc-mix.json
    bevnav eval POLICY --benchmark proc:rooms --worlds 0-99 [--subgoals 3] --json NAME/proc-rooms[-subgoals].json
    bevnav eval POLICY --benchmark proc:rooms --worlds 0-99 --subgoals 1.5 --json NAME/proc-rooms-sub15.json
    bevnav eval POLICY --world square --episodes 100 --num-envs 10 --subgoals 1.5 --json NAME/square-p0-sub15.json
    bevnav eval POLICY --benchmark barn --worlds 0-199 --subgoals 1.5 --json NAME/barn-sub15.json
    bevnav map --world square --out maps/square.yaml        # the map round trip:
    bevnav eval POLICY --world maps/square.yaml --episodes 100 --num-envs 10 --json NAME/square-map.json
    bevnav eval POLICY --world square --episodes 100 --num-envs 10 --json NAME/square-p0.json
    bevnav eval POLICY --world lobby --pedestrians P --episodes 100 --num-envs 10 --json NAME/lobby-pP.json

A policy trained with ``--subgoals`` is handed them in every evaluation unless ``--subgoals 0``
is given: its columns without a ``-sub15`` or ``-subgoals`` suffix were written with ``--subgoals 0``.

Answer: docs/experiments.md, "Procedural worlds against BARN" and "Training on open-ended fields".
"""

from __future__ import annotations

import json
import pathlib
import sys

from bevnav.analysis.stats import bootstrap_interval
from bevnav.reproduce.paired import compare_reports
from bevnav.sim.procedural import MIXES, mix_family

ROOT = pathlib.Path("benchmarks/results/proc_worlds")
SETS = ["barn", "barn-stochastic", "barn-sub15", "proc-clutter", "proc-field", "proc-field-1000", "proc-field-sub15",
        "proc-mix", "proc-rooms", "proc-rooms-subgoals", "proc-rooms-sub15", "square-p0", "square-p0-sub15",
        "square-map", "lobby-p0", "lobby-p5", "lobby-p10", "lobby-p15", "lobby-p20"]


def _cell(report: dict | None) -> str:
    if report is None:
        return "-"
    m = report["metrics"]
    lo, hi = m["sr_ci"]
    text = f"{m['sr']:.2f} [{lo:.2f}, {hi:.2f}]"
    if "score" in m:
        text += f"; score {m['score']:.3f}"
    return text


def folder(name: str) -> pathlib.Path:
    """Where NAME's evaluations are: ``ROOT / NAME``, or NAME itself when it is a folder (e.g.
    a reproduce run's ``artifacts/runs/reproduce/bevnav-s0/eval``, whose Table 1-2 reports use
    the same episodes and file names)."""
    return pathlib.Path(name) if pathlib.Path(name).is_dir() else ROOT / name


def main(names: list[str]) -> None:
    names = names or sorted(p.name for p in ROOT.iterdir() if p.is_dir())
    files = {n: {s: folder(n) / f"{s}.json" for s in SETS} for n in names}
    reports = {n: {s: json.loads(f.read_text()) for s, f in files[n].items() if f.is_file()} for n in names}
    print("| policy | " + " | ".join(SETS) + " |")
    print("| --- |" + " --- |" * len(SETS))
    for n in names:
        print(f"| {n} | " + " | ".join(_cell(reports[n].get(s)) for s in SETS) + " |")
    print("\nproc-mix by family (SR over its worlds; world N is of family N % 3):\n")
    for n in names:
        rows = reports[n].get("proc-mix", {}).get("per_world", [])
        by = {f: [r["success"] for r in rows if mix_family("mix", int(r["world"].rsplit(":", 1)[1])) == f]
              for f in MIXES["mix"]}
        if rows:
            print(f"- {n}: " + ", ".join(f"{f} {sum(v)}/{len(v)}" for f, v in by.items() if v))
    base = names[0]
    print(f"\nPaired with {base} (SR {base} - SR other [95 %], worlds or episodes only one side solves, "
          "exact McNemar p):\n")
    for n in names[1:]:
        for s in SETS:
            if s in reports[base] and s in reports[n]:
                (x,) = compare_reports([files[base][s]], [files[n][s]])
                lo, hi = x["diff_ci"]
                score = _score_difference(reports[base][s], reports[n][s])
                print(f"- {n}, {s}: {x['sr_a'] - x['sr_b']:+.2f} [{lo:+.2f}, {hi:+.2f}], "
                      f"{x['a_only']} / {x['b_only']}, p = {x['p']:.2g}{score}")


def _score_difference(a: dict, b: dict) -> str:
    """For BARN: the mean BARN score difference world by world, with a bootstrap interval."""
    if "score" not in a["metrics"]:
        return ""
    score_b = {r["world"]: r["score"] for r in b["per_world"]}
    diff = [r["score"] - score_b[r["world"]] for r in a["per_world"] if r["world"] in score_b]
    lo, hi = bootstrap_interval(diff)
    return f"; score {sum(diff) / len(diff):+.3f} [{lo:+.3f}, {hi:+.3f}]"


if __name__ == "__main__":
    main(sys.argv[1:])
