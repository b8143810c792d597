"""How much faster is a world set played 10 worlds at a time? (issue #40, 2026-12-22)

Plays one policy on BARN worlds 0..N-1 (60 for the figure) one world at a time (``batch=1``,
the code before ``play_worlds``) and 10 at a time, one torch and numba thread, in one sitting,
and writes the wall-clock seconds and how many worlds' outcomes agree to JSON:

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python experiments/world_batch_speed.py POLICY --worlds 60 \\
        --json benchmarks/results/world_batch_speed.json

Answer: docs/experiments.md, "Training on open-ended fields".
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import torch

from bevnav.machine import machine_info
from bevnav.worldsets import evaluate_worlds


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("policy")
    p.add_argument("--worlds", type=int, default=20, help="BARN worlds 0..N-1")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    ids = list(range(args.worlds))
    evaluate_worlds(args.policy, "barn", ids[:1])  # numba compilation and caches, outside the timings
    out = {"policy": args.policy, "worlds": ids, "machine": machine_info(torch_threads=1)}
    rows = {}
    for batch in (1, 10):
        t = time.perf_counter()
        report = evaluate_worlds(args.policy, "barn", ids, batch=batch)
        out[f"batch_{batch}_s"] = round(time.perf_counter() - t, 1)
        rows[batch] = report["per_world"]
        out[f"batch_{batch}_sr"] = report["metrics"]["sr"]
    out["speedup"] = round(out["batch_1_s"] / out["batch_10_s"], 2)
    out["same_outcome"] = sum((a["success"], a["collision"]) == (b["success"], b["collision"])
                              for a, b in zip(rows[1], rows[10]))
    print(json.dumps(out, indent=2))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
