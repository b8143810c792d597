"""Does a smaller BEV encoder make the update faster? FLOPs against milliseconds per update.

Answered 2026-12-21 (docs/learner_bench.md, "FLOPs are not the time"): no, not in proportion.
On this 2-core AMD EPYC (AVX2), 1 thread, batch 64 of real Square-World clouds, pool flatten,
2.6x fewer FLOPs (the `cpu` preset's dense 32 -> 64 conv on the 8 x 16 map replaced by a fifth
sparse block and a 32-channel dense conv on 4 x 8) made a sac-b update 1.21x faster and a
bevnav update 1.25x: the update is bound by per-op overhead and memory-bound ops on skinny
tensors (gathers, norms, the pillar net over 65k points), not by GEMM throughput.

``s3d64`` is ``bevnav train --bev-blocks 3`` (the last stage on 16 x 32 cells of 0.6 m; finer,
not cheaper: docs/perception.md, "Finer last-stage cells").

Run: ``NUMBA_NUM_THREADS=1 python experiments/bev_flops_vs_time.py [METHODS [VARIANTS]]``, e.g.
``sac-b,bevnav`` (the default) and ``cpu,s3d64`` (default: all; ~2.5 min, idle machine).
"""

import statistics
import sys

import torch
from torch.utils.flop_counter import FlopCounterMode

from bevnav.bench.learner import _Case, fill_buffers
from bevnav.perception import bev
from bevnav.perception.bev import BEVConfig
from bevnav.rl import methods

VARIANTS = {  # name -> BEV config (the cpu preset first); registered as presets for this process only
    "cpu": bev.PRESETS["cpu"],
    "d32": BEVConfig(pfn_channels=16, sparse_channels=(8, 16, 32, 32), subm_per_block=0, dense_channels=(32,)),
    "d16": BEVConfig(pfn_channels=16, sparse_channels=(8, 16, 32, 32), subm_per_block=0, dense_channels=(16,)),
    "s5d64": BEVConfig(pfn_channels=16, sparse_channels=(8, 16, 32, 32, 32), subm_per_block=0, dense_channels=(64,)),
    "s5d32": BEVConfig(pfn_channels=16, sparse_channels=(8, 16, 32, 32, 32), subm_per_block=0, dense_channels=(32,)),
    "p8s16d32": BEVConfig(pfn_channels=8, sparse_channels=(8, 16, 16, 32), subm_per_block=0, dense_channels=(32,)),
    "s3d64": BEVConfig(pfn_channels=16, sparse_channels=(8, 16, 32), subm_per_block=0, dense_channels=(64,)),
}


def main() -> None:
    torch.set_num_threads(1)
    for name, config in VARIANTS.items():
        bev.PRESETS[name] = config
        methods.SCALES[name] = {"preset": name, "hidden_dim": 256}
    buffers, _ = fill_buffers(300, 4, 0, False)
    wanted = sys.argv[1].split(",") if len(sys.argv) > 1 else ["sac-b", "bevnav"]
    variants = sys.argv[2].split(",") if len(sys.argv) > 2 else list(VARIANTS)
    cases = []
    for name in variants:
        for method in wanted:
            for n in (1, 3) if method == "bevnav" else (1,):
                case = _Case(method, name, buffers, 64, 0, "cpu", pool="flatten", n_step=n)
                case.run_pairs(3, timed=False)
                batch = case.sample()
                with FlopCounterMode(display=False) as fc, torch.no_grad():
                    case.agent.encoder(batch["obs"])
                cases.append((name, method, n, case, case.gflop(), fc.get_total_flops() / 1e6))
    for _ in range(3):  # round-robin, so a load change hits every case alike
        for c in cases:
            c[3].run_pairs(8)
    for name, method, n, case, gflop, fwd in cases:
        params = sum(p.numel() for p in case.agent.encoder.parameters())
        print(f"{name:9s} {method:7s} n{n}  encoder {params:7d} params, forward {fwd:5.0f} MFLOP;  "
              f"update {gflop:5.2f} GFLOP, {statistics.median(case.times['update']):6.1f} ms", flush=True)


if __name__ == "__main__":
    main()
