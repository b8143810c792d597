"""The jobs of a reproduce, plain functions: Ray runs them as tasks, the serial executor calls
them. A training job trains (or resumes) one run and evaluates its final policy in the table's
settings; an evaluation job evaluates a run trained earlier; the floor is the goal-seeker's."""

from __future__ import annotations

import json
import os
import pathlib
import time

from bevnav.errors import BevnavError
from bevnav.reproduce.cache import (eval_paths, eval_spec, report_eval_code, reusable,
                                    same_episode_set)
from bevnav.reproduce.config import WORKER_ENV, ReproduceConfig


def _worker_threads() -> None:
    """One thread per job: :data:`WORKER_ENV` into the environment before the job's first torch or
    numba work, and numba's config re-read at once. numba reads ``NUMBA_NUM_THREADS`` at import
    and refuses a changed value at its next compile once its threads run: in a serial reproduce
    (the CLI's own process, numba imported before the job) a kernel not yet in the cache crashed
    the run so. Where the threads already run, the variable stays as it is and the pool is capped
    with ``numba.set_num_threads`` (the count changes results: docs/experiments.md)."""
    import numba
    from numba.np.ufunc import parallel

    running = parallel._is_initialized  # numba's own test before it refuses a new count
    for k, v in WORKER_ENV.items():
        if not (running and k == "NUMBA_NUM_THREADS"):
            os.environ.setdefault(k, v)
    if running:
        numba.set_num_threads(1)
    else:
        numba.core.config.reload_config()


def train_job(cfg_dict: dict) -> dict:
    """Train (or resume) one run to its step budget and mark it done."""
    _worker_threads()
    # torch and numba load only after _worker_threads has set the task's threads (WORKER_ENV)
    from bevnav.train import train
    from bevnav.runs import TrainConfig, load_checkpoint

    cfg = TrainConfig.from_dict(cfg_dict)
    out = pathlib.Path(cfg.out)
    t0 = time.time()
    # Ctrl-C (serial executor; a cancelled Ray task) checkpoints, then stops the reproduce as
    # interrupted rather than as a failed run
    # without a checkpoint it starts again from 0 (a run copied without one): check_run_dir has
    # checked that any config already there is this one, so what is overwritten is its own stub
    train(cfg, resume=(out / "checkpoint.pt").exists(), progress=False, reraise_interrupt=True, overwrite=True)
    step = int(load_checkpoint(out / "checkpoint.pt")["step"])
    if not (out / "done.json").exists() or step < cfg.steps:  # interrupted: leave it resumable, not done
        raise BevnavError(f"{out}: training stopped at step {step} of {cfg.steps}")
    info = {"run": out.name, "step": step, "wall_s": round(time.time() - t0, 1)}
    return info


def eval_job(run_dir: str, world: str, pedestrians: int, rc_dict: dict) -> dict:
    """Evaluate a run's final policy in ``(world, pedestrians)``; writes the JSON and the plot."""
    _worker_threads()
    import torch

    from bevnav.analysis.figures import plot_trajectories
    from bevnav.evaluate import evaluate_policy
    from bevnav.runs import open_policy

    torch.set_num_threads(1)
    rc = ReproduceConfig(**rc_dict)
    run = pathlib.Path(run_dir)
    t0 = time.time()
    policy = open_policy(run / "policy.pt", device=rc.device)
    report, eps = evaluate_policy(policy, eval_spec(policy, world, pedestrians, rc), episodes=rc.episodes,
                                  seed=rc.episode_seed, num_envs=rc.eval_envs, device=rc.device)
    report["run"] = run.name
    js, png = eval_paths(run, world, pedestrians, rc.collision)
    replaced = save_report(js, report, rc, time.time() - t0)
    plot_trajectories(eps, world, png, title=f"{run.name} in {world}, {pedestrians} pedestrians: "
                                             f"SR {report['metrics']['sr']:.2f}")
    return {"run": run.name, "setting": f"{world}-p{pedestrians}", "sr": report["metrics"]["sr"],
            **({"replaced": replaced} if replaced else {})}


def save_report(path: pathlib.Path, report: dict, rc: ReproduceConfig, seconds: float) -> dict | None:
    """Write an evaluation report atomically with its wall ``seconds`` (``wall_s``, for the dry
    run's estimate: :func:`bevnav.reproduce.estimate.eval_line`) and what it replaces
    (``replaced``, :func:`replaced_report`); returns the latter."""
    from bevnav.atomic import atomic_write_text

    report["wall_s"] = round(seconds, 1)
    if (replaced := replaced_report(path, report, rc)) is not None:
        report["replaced"] = replaced
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(report, indent=1) + "\n")
    return replaced


#: what an episode's ending is, for comparing an evaluation with the one it replaces
ENDING = ("success", "collision", "timeout", "steps")


def replaced_report(path: pathlib.Path, report: dict, rc: ReproduceConfig) -> dict | None:
    """What a new evaluation report replaces at ``path``: the old one's evaluation code and SR,
    and in how many episodes the two differ (:data:`ENDING`), when the old one played the same
    policy step on the same episode set (a ``--same-code`` redo); None otherwise (no old report,
    an unreadable one, another policy or episode set: nothing to compare)."""
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not (isinstance(old, dict) and same_episode_set(old, rc) and old.get("policy_step") == report.get("policy_step")
            and len(old.get("episodes", ())) == len(report["episodes"])):
        return None
    changed = sum(any(a.get(k) != b.get(k) for k in ENDING) for a, b in zip(old["episodes"], report["episodes"]))
    return {"eval_code": report_eval_code(old), "sr": old.get("metrics", {}).get("sr"), "episodes_changed": changed}


def train_and_eval_job(cfg_dict: dict, settings: list[tuple[str, int]], rc_dict: dict) -> list[dict]:
    """:func:`train_job`, then :func:`eval_job` of the run in each ``(world, pedestrians)``."""
    results = [{"job": "train", **train_job(cfg_dict)}]
    for world, peds in settings:
        results.append({"job": "eval", **eval_job(cfg_dict["out"], world, peds, rc_dict)})
    return results


def floor_eval(world: str, pedestrians: int, rc: ReproduceConfig) -> dict:
    """The scripted goal-seeker (turns to the goal, ignores obstacles) on the table's episode set
    for ``(world, pedestrians)``: the SR any learned policy should beat. Cached as JSON under
    ``rc.out/goal-seeker/eval`` (redone, like the runs' evaluations, for another episode set or,
    with ``rc.same_code``, another evaluation code); no training, so it runs here and not as a Ray task."""
    from bevnav.evaluate import SCRIPTED, evaluate_policy, planner_policy

    path, _ = eval_paths(pathlib.Path(rc.out) / SCRIPTED, world, pedestrians, rc.collision)
    if path.exists():
        r = json.loads(path.read_text())
        if reusable(r, rc):
            return r
    t0 = time.time()
    policy = planner_policy(SCRIPTED, world)
    report, _ = evaluate_policy(policy, eval_spec(policy, world, pedestrians, rc), episodes=rc.episodes,
                                seed=rc.episode_seed, num_envs=rc.eval_envs)
    save_report(path, report, rc, time.time() - t0)
    return report
