"""Training throughput: env steps/s and updates/s of each method with `bevnav reproduce`'s recipe.

Each method trains a short run in a temporary directory with the configuration
``bevnav reproduce`` gives its runs (Square-World, 4 envs, 0.5 updates per env step, one torch
thread, ``--pool flatten`` for the BEV methods; :func:`bevnav.reproduce.config.run_config`),
no evaluations and no checkpoints on the way. The rates are the medians over the logging
intervals that start after the first update (the first interval pays for the random warm-up
and numba's first calls), read from the run's ``losses.csv``. One method at a time, in this
process: set ``NUMBA_NUM_THREADS=1`` as training does.
Run: ``bevnav bench train --json benchmarks/results/train.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import os
import statistics
import sys
import tempfile
import time

from bevnav.cli import field_as_flag
from bevnav.errors import BevnavError
from bevnav.machine import loadavg, machine_info
from bevnav.reproduce.config import ReproduceConfig, run_config
from bevnav.reproduce.tables import RunSpec
from bevnav.rl.methods import SCALES

METHODS = ("sac-b", "drq-b", "curl-b", "bevnav", "sac-p", "dmcl")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--steps", type=int, default=1400, help="env steps per run (default 1400)")
    parser.add_argument("--warmup", type=int, default=400, help="random-action env steps first (default 400)")
    parser.add_argument("--log-every", type=int, default=200, help="env steps per logging interval (default 200)")
    parser.add_argument("--preset", choices=list(SCALES), default="cpu")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cloud-history", nargs="+", type=int, default=[0], metavar="FRAMES",
                        help="time each method with each of these past-cloud counts (bevnav train --cloud-history; "
                             "default 0: none), e.g. 0 3")
    parser.add_argument("--history-stride", type=int, default=1, help="steps between the past clouds (default 1)")
    parser.add_argument("--history-points", type=int, default=0, help="points kept of each past cloud (default 0: all)")
    parser.add_argument("--quick", action="store_true", help="tiny runs (a smoke run, not a measurement)")


def bench_config(method: str, args: argparse.Namespace, out_dir: str, history: int = 0):
    """The TrainConfig ``method`` is timed with: ``bevnav reproduce``'s recipe for ``args.steps``
    env steps, with ``history`` past clouds (None: a depth-image method asked for past clouds)."""
    import dataclasses

    rc = ReproduceConfig(out=out_dir, preset=args.preset, steps=args.steps, device=args.device)
    rc.train.update(warmup=args.warmup, log_every=args.log_every, eval_every=10**9, checkpoint_every=10**9,
                    save_buffer=False, keep_policies=False)
    cfg = run_config(RunSpec(method, args.seed), rc)
    if history and cfg.sac.encoder == "depth":
        return None  # past clouds are for point-cloud encoders (a depth method stacks frames instead)
    if history:
        env = cfg.env.replace(cloud_history=history, history_stride=args.history_stride,
                              history_points=args.history_points)
        cfg = dataclasses.replace(cfg, env=env, out=f"{cfg.out}-history{history}")
    return cfg


def time_run(cfg) -> dict:
    """Train ``cfg`` (a :func:`bench_config`); its median rates after the warm-up."""
    from bevnav.train import train

    t0 = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):  # the run's own lines; stdout is the JSON
        train(cfg, progress=False)
    wall = time.perf_counter() - t0
    with open(os.path.join(cfg.out, "losses.csv")) as f:
        rows = [r for r in csv.DictReader(f) if int(r["step"]) > cfg.warmup + cfg.log_every]
    if not rows:
        raise SystemExit(f"bench train: {cfg.method}: no logging interval after the warm-up "
                         f"(steps {cfg.steps}, warmup {cfg.warmup}, log every {cfg.log_every})")
    med = lambda k: round(statistics.median(float(r[k]) for r in rows), 2)
    env = cfg.env
    history = env.cloud_history
    return {"method": cfg.method, "preset": cfg.preset, "encoder": cfg.sac.encoder, "aux": list(cfg.sac.aux),
            "cloud_history": history, "history_stride": env.history_stride if history else None,
            "history_points": (env.history_points or None) if history else None,
            "env_steps_per_s": med("env_steps_per_s"), "updates_per_s": med("updates_per_s"),
            "intervals": len(rows), "wall_s": round(wall, 1)}


def bench_configs(args: argparse.Namespace, out_dir: str) -> list:
    """Every (method, past clouds) run's config, built before the first run trains so that a value
    out of range (``--steps 0``, ``--history-stride 0``, a negative ``--cloud-history``) is a
    one-line error naming its flag, not a failure minutes in. None for a skipped depth method."""
    try:
        return [(m, h, bench_config(m, args, out_dir, h)) for m in args.methods for h in args.cloud_history]
    except BevnavError as exc:
        raise field_as_flag(exc, args) from None


def run(args: argparse.Namespace) -> dict:
    import numba

    if args.quick:
        args.steps, args.warmup, args.log_every = 160, 80, 20  # warm-up > a batch of rows: updates from its end
    load = loadavg()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bevnav-bench-train-") as tmp:
        for m, h, cfg in bench_configs(args, tmp):
            if cfg is None:
                print(f"bench train: {m}: no past clouds for a depth-image method, skipped", file=sys.stderr)
                continue
            rows.append(time_run(cfg))
            print(f"bench train: {m}" + (f" with {h} past clouds" if h else "") +
                  f": {rows[-1]['env_steps_per_s']} env steps/s, {rows[-1]['updates_per_s']} updates/s",
                  file=sys.stderr, flush=True)
    return {
        "benchmark": "train",
        "machine": machine_info(torch_threads=1, numba_threads=numba.get_num_threads(),
                                loadavg_1min_before_after=[load, loadavg()]),
        "settings": {"world": "square", "steps": args.steps, "warmup": args.warmup, "log_every": args.log_every,
                     "recipe": "bevnav reproduce's (run_config): 4 envs, 0.5 updates per env step, 1 thread, "
                               "pool flatten for BEV methods",
                     "rate": "median over the logging intervals after the first one that follows the warm-up"},
        "methods": rows,
    }
