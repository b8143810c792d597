"""Simulator throughput: env steps/s for one env and for a batched vector env, and the crowd
step beside PySocialForce on the same scene (a ratio in the same run).

Two drivers: ``random`` (uniform random actions: episodes end often in collisions, so the
figure includes the cost of resets, i.e. spawn sampling and path planning) and ``spin``
(turning in place: no collisions, resets only at the step limit, i.e. the steady cost of a
step: robot, crowd, ray cast, point sampling). Medians over repeats. Each case runs with each
collision model asked for (``--collision``: the 0.3 m disc, the P3-DX rectangle).
Run: ``bevnav bench sim --json benchmarks/results/sim.json``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from bevnav.machine import machine_info

CASES = (("square", 0), ("lobby", 20))


def _time_env(world: str, pedestrians: int, num_envs: int, steps: int, repeats: int, seed: int,
              driver: str = "random", collision: str = "disc") -> dict:
    from bevnav.envs import make_env, make_vec_env

    rng = np.random.default_rng(seed)

    def action(n):
        if driver == "spin":
            return np.tile([-1.0, 0.5], (n, 1))  # v = 0, w = 0.5 rad/s
        return rng.uniform(-1, 1, (n, 2))

    if num_envs == 1:
        env = make_env(world, pedestrians=pedestrians, seed=seed, collision=collision)
        env.reset()

        def run():
            for _ in range(steps):
                _, _, term, trunc, _ = env.step(action(1)[0])
                if term or trunc:
                    env.reset()
    else:
        env = make_vec_env(world, pedestrians=pedestrians, num_envs=num_envs, seed=seed, collision=collision)
        env.reset()

        def run():
            for _ in range(steps):
                env.step(action(num_envs))

    run()  # warm-up: numba compilation and caches
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        rates.append(steps * num_envs / (time.perf_counter() - t0))
    return {"world": world, "pedestrians": pedestrians, "num_envs": num_envs, "driver": driver, "collision": collision,
            "steps_per_s": round(statistics.median(rates), 1), "steps_per_s_all": [round(r, 1) for r in rates]}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--steps", type=int, default=300, help="steps per timed run (default 300)")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs, median reported (default 5)")
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 16], help="env counts (default 1 16)")
    parser.add_argument("--seed", type=int, default=0)
    from bevnav.sim.world import COLLISION_MODELS

    parser.add_argument("--collision", nargs="+", default=list(COLLISION_MODELS), choices=COLLISION_MODELS,
                        help="collision models to time (default both)")
    parser.add_argument("--no-crowd", action="store_true", help="skip the PySocialForce comparison")
    parser.add_argument("--quick", action="store_true", help="few steps and repeats (a smoke run)")


def run(args: argparse.Namespace) -> dict:
    import numba

    steps, repeats = (30, 2) if args.quick else (args.steps, args.repeats)
    out = {
        "benchmark": "sim",
        "machine": machine_info(numba_threads=numba.get_num_threads()),
        "sensor": "d435 (80 x 60 rays, 1024 points)",
        "drivers": {"random": "uniform random actions, autoreset (resets included)",
                    "spin": "turn in place (steady stepping cost, few resets)"},
        "env": [_time_env(w, p, n, steps, repeats, args.seed, d, c) for c in args.collision for d in ("random", "spin")
                for w, p in CASES for n in args.envs],
    }
    if not args.no_crowd:
        from bevnav.bench.crowd import crowd_vs_pysocialforce

        out["crowd"] = crowd_vs_pysocialforce(num_pedestrians=20, steps=10 if args.quick else 50,
                                              repeats=2 if args.quick else 5)
    return out
