"""A/B of the pillar net's backward: autograd on the points that hold a pillar's max only (the
default) against autograd on every point (``PillarFeatureNet.grad_max_points_only = False``).

Both cases of each method live in one process and are timed round-robin (5 update pairs a
round), so a burst of load from elsewhere spreads over both; the figures are per update, median
over pairs, as ``bevnav bench learner``'s ``update_ms``. Writes a JSON with the machine.

    NUMBA_NUM_THREADS=1 python tools/ab_pillar_grad.py --methods sac-b bevnav --rounds 4 --json out.json
"""

from __future__ import annotations

import argparse
import json
import statistics

import torch

from bevnav.bench.learner import _Case, fill_buffers
from bevnav.machine import loadavg, machine_info
from bevnav.perception.pillars import PillarFeatureNet


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", nargs="+", default=["sac-b", "bevnav"])
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--json", default=None, help="write the result here")
    args = ap.parse_args()
    torch.set_num_threads(1)
    load_before = loadavg()
    buffers, _ = fill_buffers(300, 4, 0, False)
    cases = {}
    for method in args.methods:
        for max_points in (False, True):
            case = _Case(method, "cpu", buffers, 64, 0, "cpu", pool="flatten")
            for module in case.agent.modules():
                if isinstance(module, PillarFeatureNet):
                    module.grad_max_points_only = max_points
            cases[f"{method} {'max-points' if max_points else 'all-points'}"] = case
    for case in cases.values():
        case.run_pairs(2, timed=False)
    for _ in range(args.rounds):
        for case in cases.values():
            case.run_pairs(5)
    result = {"machine": machine_info(torch_threads=1, loadavg_1min_before_after=[load_before, loadavg()]),
              "cases": {name: {"update_ms": round(statistics.median(c.times["update"]), 2), "pairs": len(c.times["update"])}
                        for name, c in cases.items()}}
    print(json.dumps(result, indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
