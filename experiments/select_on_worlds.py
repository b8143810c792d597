"""Which of a run's kept policies to report on a world set: chosen on held-out *validation* worlds.

A run trained on procedural worlds keeps a policy every ``--eval-every`` steps under
``RUN/policies/``; choosing among them by their BARN or test-world SR would tune to the test.
This evaluates each candidate (every ``--stride``-th kept policy from ``--from`` on, and the
final ``policy.pt``) on validation worlds of a procedural family (default ``proc:field``
worlds 100-149: held-out seeds 1,000,100-1,000,149, disjoint from the test set's 0-99 and from
training's seeds below 1,000,000), picks the best SR (then the shorter mean time), and prints
one JSON line; the chosen policy then plays the test sets once (experiments/proc_worlds.py's
commands). Session 38 (2026-12-25) chose so between the 1-hour and 2-hour policies of the
field runs: docs/experiments.md, "Two hours on open-ended fields".

    python experiments/select_on_worlds.py runs/proc/bevnav-field-s103 --from 100000 --stride 3 \\
        --json benchmarks/results/proc_worlds/select-field-s103.json
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

from bevnav.runs import kept_policies
from bevnav.worldsets import evaluate_worlds, parse_ids


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", help="run directory with policies/ and policy.pt")
    ap.add_argument("--benchmark", default="proc:field", help="procedural world set of the validation (default proc:field)")
    ap.add_argument("--worlds", default="100-149", help="validation world ids (default 100-149; the test set is 0-99)")
    ap.add_argument("--from", dest="start", type=int, default=0, help="only policies kept at this env step or later")
    ap.add_argument("--stride", type=int, default=1, help="every N-th kept policy (default 1: all)")
    ap.add_argument("--collision", default="footprint", help="collision model (default footprint, as the test sets)")
    ap.add_argument("--json", default=None, help="write every candidate's result and the choice here")
    args = ap.parse_args()
    ids = parse_ids(args.worlds)
    if min(ids) < 100:
        raise SystemExit(f"select_on_worlds: --worlds {args.worlds} overlaps the test set (0-99)")
    run = pathlib.Path(args.run)
    kept = [(s, p) for s, p in kept_policies(run) if s >= args.start][::args.stride]
    candidates = [(s, str(p)) for s, p in kept] + [("final", str(run / "policy.pt"))]
    results = []
    for step, path in candidates:
        m = evaluate_worlds(path, args.benchmark, ids, collision=args.collision)["metrics"]
        results.append({"step": step, "policy": path, "sr": m["sr"], "sr_ci": m["sr_ci"],
                        "collision_rate": m["collision_rate"], "timeout_rate": m["timeout_rate"]})
        print(f"select_on_worlds: {step}: validation SR {m['sr']:.2f}", file=sys.stderr, flush=True)
    best = max(results, key=lambda r: r["sr"])  # ties: the earlier candidate
    out = {"run": str(run), "benchmark": args.benchmark, "validation_worlds": args.worlds,
           "collision": args.collision, "candidates": results, "chosen": best["policy"]}
    print(json.dumps({"chosen": best["policy"], "step": best["step"], "validation_sr": best["sr"]}))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
