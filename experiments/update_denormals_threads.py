"""What do flushing denormals and a second torch thread buy a SAC update?

Answered 2026-12-21 (docs/learner_bench.md, "Denormals and threads"). One process builds
sac-b, drq-b and bevnav (3-step returns, the ``fast`` recipe's) agents on the same real
Square-World replay (cpu preset, batch 64, pool flatten) and times their updates round-robin
with ``torch.set_flush_denormal`` off and on, at 1 and 2 torch threads; it prints the median
ms per update of each setting and the GFLOP of one update (torch.utils.flop_counter).

Run on an idle machine: ``NUMBA_NUM_THREADS=1 python experiments/update_denormals_threads.py`` (~3 min).
"""

import json
import statistics

import torch

from bevnav.bench.learner import _Case, fill_buffers
from bevnav.machine import machine_info


def main() -> None:
    buffers, _ = fill_buffers(300, 4, 0, False)
    cases = {name: _Case(method, "cpu", buffers, 64, 0, "cpu", pool="flatten", n_step=n)
             for name, method, n in (("sac-b", "sac-b", 1), ("drq-b", "drq-b", 1), ("bevnav-n3", "bevnav", 3))}
    gflop = {name: c.gflop() for name, c in cases.items()}
    for c in cases.values():
        c.run_pairs(3, timed=False)
    times: dict = {}
    for _ in range(4):  # round-robin: a load change hits every setting alike
        for threads in (1, 2):
            torch.set_num_threads(threads)
            for flush in (False, True):
                torch.set_flush_denormal(flush)
                for name, c in cases.items():
                    c.times["update"] = []
                    c.run_pairs(4)
                    times.setdefault(f"{name} threads={threads} flush={flush}", []).extend(c.times["update"])
    torch.set_flush_denormal(False)
    out = {"machine": machine_info(), "gflop_per_update": gflop,
           "update_ms": {k: round(statistics.median(v), 1) for k, v in times.items()}}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
