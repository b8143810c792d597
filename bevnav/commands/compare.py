"""``bevnav compare RUN [RUN ...] --vs RUN [RUN ...]``: two groups of runs on the same episodes.

Or two lists of evaluation JSONs (``bevnav eval --json``), the i-th of A paired with the i-th
of B and all pooled: ``bevnav compare a/sq.json a/lobby.json --vs b/sq.json b/lobby.json``.

Every evaluation of a run (``<run>/eval/<world>-p<N>[-footprint].json``, as ``bevnav reproduce``
writes them) that every run of both groups has is paired episode by episode, seed i of A with
seed i of B: per setting, Table 2's crowds pooled and everything pooled, the episodes only one
side solves and the exact McNemar test (:mod:`bevnav.reproduce.paired`). Pooling seeds asks
whether these trained policies differ on these episodes; how methods differ across seeds is
what ``docs/results/summary.md``'s aggregates say.
"""

from __future__ import annotations

import argparse
import json
import pathlib

from bevnav.cli import UserError, output_paths
from bevnav.reproduce.paired import UnpairedReports, compare_reports, compare_runs, compare_table

HELP = "compare two groups of runs on the same fixed episodes: paired successes, exact McNemar p"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("a", nargs="+", metavar="RUN",
                   help="run directories of A (with eval/*.json), one per seed; or evaluation JSONs of A")
    p.add_argument("--vs", nargs="+", required=True, metavar="RUN",
                   help="run directories of B, seeds in the same order; or B's evaluation JSONs, in A's order")
    p.add_argument("--collision", default="both", choices=["disc", "footprint", "both"],
                   help="which evaluations to pair (default both, one block each)")
    p.add_argument("--json", default=None, help="write the lines (counts, SRs, p, outcomes) here")


def run(args: argparse.Namespace) -> int:
    given = [pathlib.Path(r) for r in [*args.a, *args.vs]]
    if all(p.suffix == ".json" for p in given):  # evaluation reports, not run directories
        missing = [p for p in given if not p.is_file()]
        if missing:
            raise UserError(f"{missing[0]}: no such evaluation JSON")
        output_paths(json=args.json)
        try:
            lines = compare_reports(given[:len(args.a)], given[len(args.a):])
        except UnpairedReports as exc:
            raise UserError(str(exc)) from None
        return _print(lines, args)
    for r in [*args.a, *args.vs]:
        if not (pathlib.Path(r) / "eval").is_dir():
            raise UserError(f"{r}: no eval/ folder (a run directory evaluated by `bevnav reproduce`?)")
    output_paths(json=args.json)
    models = ["disc", "footprint"] if args.collision == "both" else [args.collision]
    try:
        lines = [x for m in models for x in compare_runs([pathlib.Path(r) for r in args.a],
                                                         [pathlib.Path(r) for r in args.vs], m)]
    except UnpairedReports as exc:
        raise UserError(str(exc)) from None
    if not lines:
        raise UserError("no setting is evaluated in every run of both groups"
                        + ("" if args.collision == "both" else f" with --collision {args.collision}"))
    return _print(lines, args)


def _print(lines: list[dict], args: argparse.Namespace) -> int:
    print(f"A: {', '.join(args.a)}\nB: {', '.join(args.vs)}")
    print("\n".join(compare_table(lines)))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(lines, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0
