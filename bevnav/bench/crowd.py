"""Crowd step speed: bevnav's batched social force (:class:`bevnav.sim.crowd.Crowd`) beside PySocialForce.

Both simulate the same pedestrians of a scenario (default: the lobby with 20, spawned from
one seed) with the same static obstacles: ours as capsules, PySocialForce as the walls'
centre lines, which it samples into points (its normal API, ``resolution = 10`` per metre).
Both take the same substeps per 0.1 s of simulated time (``ceil(0.1 / dt)`` = 3 at 25 Hz).
Only the crowd step is timed (no sensor, no env). Figures are seconds per 0.1 s of
simulated time, medians over ``repeats`` runs of ``steps`` steps, measured in one process
so the ratios compare like with like. ::

    bevnav bench crowd -- --pedestrians 20 --steps 50 --repeats 5
    python -c "from bevnav.bench.crowd import crowd_vs_pysocialforce as b; print(b())"
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import tempfile
import time

import numpy as np

from bevnav.sim.crowd import Crowd, SocialForceParams, spawn_positions
from bevnav.sim.geometry import capsules_from_prisms
from bevnav.sim.scenario import load_scenario, pedestrian_routes, select_pedestrians

CONTROL_PERIOD = 0.1  # seconds of simulated time per env step


def wall_segments(boxes: np.ndarray, max_z0: float = 1.7) -> np.ndarray:
    """Centre lines (N, 4) x1, y1, x2, y2 of the boxes along their long axis (PEDSIM's obstacle lines)."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    b = b[b[:, 5] < max_z0]
    along_x = b[:, 3] >= b[:, 4]
    ux = np.where(along_x, np.cos(b[:, 2]), -np.sin(b[:, 2]))
    uy = np.where(along_x, np.sin(b[:, 2]), np.cos(b[:, 2]))
    half = np.maximum(b[:, 3], b[:, 4])
    return np.stack([b[:, 0] - half * ux, b[:, 1] - half * uy, b[:, 0] + half * ux, b[:, 1] + half * uy], axis=1)


def import_pysocialforce():
    """``import pysocialforce`` without its side effects: on import it sets the root logger to
    DEBUG with a console handler and opens ``file.log`` in the working directory."""
    import logging
    import sys

    if "pysocialforce" in sys.modules:
        return sys.modules["pysocialforce"]
    root = logging.getLogger()
    level, handlers, disabled = root.level, list(root.handlers), logging.root.manager.disable
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp:
        os.chdir(tmp)
        logging.disable(logging.INFO)  # its import (matplotlib) logs at DEBUG through that handler
        try:
            import pysocialforce
        finally:
            logging.disable(disabled)
            os.chdir(cwd)
            for h in root.handlers[:]:
                if h not in handlers:
                    root.removeHandler(h)
                    h.close()
            root.setLevel(level)
    return pysocialforce


def pysocialforce_simulator(pos: np.ndarray, goal: np.ndarray, segments: np.ndarray | None,
                            step_width: float, params: SocialForceParams = SocialForceParams()):
    """A ``pysocialforce.Simulator`` set up like our crowd: PEDSIM forces (its defaults), no groups,
    ``step_width`` substeps, desired speed = cap = ``params.desired_speed`` (PySocialForce takes the
    desired speed from the initial velocity, so agents start at that speed towards their goal)."""
    psf = import_pysocialforce()
    d = goal - pos
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    vel = params.desired_speed * d / np.maximum(norm, 1e-9)
    state = np.concatenate([pos, vel, goal], axis=1)
    # PedState reads these keys at the top level of the config; [scene] only for enable_group.
    config = (f"step_width = {step_width!r}\nagent_radius = {params.radius!r}\ntau = {params.relaxation_time!r}\n"
              f"max_speed_multiplier = {params.max_speed_factor!r}\n[scene]\nenable_group = false\n")
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
        f.write(config)
    try:
        obstacles = None if segments is None else [(x1, x2, y1, y2) for x1, y1, x2, y2 in segments]
        return psf.Simulator(state, groups=None, obstacles=obstacles, config_file=f.name)
    finally:
        os.unlink(f.name)


def _median_time(fn, steps: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            fn()
        times.append((time.perf_counter() - t0) / steps)
    return statistics.median(times)


def crowd_vs_pysocialforce(num_pedestrians: int = 20, steps: int = 50, with_obstacles: bool = True,
                           repeats: int = 5, world: str = "lobby", num_envs: tuple[int, ...] = (1, 16),
                           seed: int = 0) -> dict:
    """Seconds per 0.1 s of simulated time: our Crowd.step at each E in ``num_envs`` (the E > 1 runs
    with both the serial and the parallel kernel) and PySocialForce, and the speed-ups."""
    s = load_scenario(world)
    picked = select_pedestrians(s, num_pedestrians)
    routes, lens = pedestrian_routes(s, picked)
    caps = capsules_from_prisms(s.boxes, s.cylinders) if with_obstacles else np.zeros((0, 5))
    params = SocialForceParams()
    n_sub = max(1, math.ceil(CONTROL_PERIOD / params.dt - 1e-9))
    rng = np.random.default_rng(seed)
    start = spawn_positions(s, picked, rng)

    out: dict = {"benchmark": "crowd", "world": world, "num_pedestrians": num_pedestrians,
                 "with_obstacles": with_obstacles, "num_obstacles": int(len(caps)), "steps": steps,
                 "repeats": repeats, "substeps_per_step": n_sub, "unit": "seconds per 0.1 s of simulated time",
                 "ours": {}}

    for E in num_envs:
        for parallel in ((False, True) if E > 1 else (False,)):
            crowd = Crowd(E, routes, lens, params, parallel=parallel)
            starts = np.stack([spawn_positions(s, picked, rng) for _ in range(E)])
            crowd.reset(np.arange(E), starts)
            obs = np.ascontiguousarray(np.broadcast_to(caps, (E,) + caps.shape))
            n_obs = np.full(E, len(caps))
            robot_pos = np.full((E, 2), -100.0)  # far away: the robot term is computed, not felt
            robot_vel = np.zeros((E, 2))

            def step(crowd=crowd, obs=obs, n_obs=n_obs, robot_pos=robot_pos, robot_vel=robot_vel):
                crowd.step(CONTROL_PERIOD, obs, n_obs, robot_pos, robot_vel, 0.3)

            for _ in range(5):  # compile (or load the cache) and warm up
                step()
            t = _median_time(step, steps, repeats)
            key = f"E{E}" + ("" if E == 1 else ("_parallel" if parallel else "_serial"))
            out["ours"][key] = {"seconds": t, "seconds_per_env": t / E}

    goal = routes[np.arange(len(picked)), 0, :2]
    segments = wall_segments(s.boxes) if with_obstacles else None
    sim = pysocialforce_simulator(start, goal, segments, CONTROL_PERIOD / n_sub, params)
    sim.step(n_sub)  # numba compile of its helpers
    t_psf = _median_time(lambda: sim.step(n_sub), max(1, steps // 5), repeats)
    out["pysocialforce"] = {"seconds": t_psf, "obstacle_points": int(sum(len(o) for o in sim.get_obstacles()))}

    best = {}
    for key, v in out["ours"].items():
        E = int(key[1:].split("_")[0])
        if E not in best or v["seconds"] < best[E]["seconds"]:
            best[E] = v
    out["speedup_vs_pysocialforce"] = {f"E{E}_per_env": t_psf / v["seconds_per_env"] for E, v in best.items()}
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--pedestrians", type=int, default=20, help="pedestrians per env (default 20)")
    parser.add_argument("--steps", type=int, default=50, help="0.1 s steps per timed run (default 50)")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs; the median is reported (default 5)")
    parser.add_argument("--world", default="lobby", help="scenario name or file (default lobby)")
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 16], help="env counts for our crowd")
    parser.add_argument("--no-obstacles", action="store_true", help="leave the static obstacles out of both")
    parser.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> dict:
    return crowd_vs_pysocialforce(num_pedestrians=args.pedestrians, steps=args.steps,
                                  with_obstacles=not args.no_obstacles, repeats=args.repeats,
                                  world=args.world, num_envs=tuple(args.envs), seed=args.seed)


if __name__ == "__main__":
    import json

    p = argparse.ArgumentParser(prog="python -m bevnav.bench.crowd")
    add_arguments(p)
    print(json.dumps(run(p.parse_args()), indent=2))
