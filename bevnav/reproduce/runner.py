"""Train and evaluate everything a table needs, as Ray tasks, skipping what is already done.

Layout under ``out`` (default ``runs/reproduce``)::

    <run>/                      a `bevnav train` run directory (config.toml, checkpoint.pt, ...)
    <run>/done.json             written by `bevnav train` when the run reached its step budget
    <run>/eval/<world>-p<N>.json  `bevnav eval` report of the final policy on the fixed episode set
    <run>/eval/<world>-p<N>.png   its trajectories

A run is *done* when ``done.json`` exists and its config equals the one asked for; a run with
a checkpoint but no ``done.json`` (an interrupted reproduce) resumes from that checkpoint. An
evaluation is done when its JSON exists for the same policy step and episode set. So running
the same ``bevnav reproduce`` again only does what is missing. A run another process is
training (its ``.lock``, :mod:`bevnav.runlock`) is *busy*: skipped, evaluations included. So is a
run another process takes after the plan was made: logged as busy when its turn comes, not failed.

Each training run is one Ray task (1 CPU, one torch and numba thread) that goes on to evaluate
its final policy in the table's settings, in the same CPU slot: an evaluation queued as a task
of its own would wait until some other training freed a CPU (hours), not just for its own run.
Evaluations of runs trained earlier are tasks of their own, submitted before the trainings.
``ray.init()`` starts a local Ray with the machine's CPUs, or joins a cluster at
``ray_address`` (every node needs bevnav installed and ``out`` on a shared filesystem). ``executor="serial"`` runs the same jobs one after another in this
process (no Ray), for debugging.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import pathlib
import socket
import threading
import time
from dataclasses import dataclass, field

from bevnav.errors import BevnavError
from bevnav.reproduce.cache import check_run_dir, eval_done, logged_step
from bevnav.reproduce.config import ReproduceConfig, run_config
from bevnav.reproduce.jobs import eval_job, train_and_eval_job
from bevnav.reproduce.tables import RunSpec, Table
from bevnav.runlock import RunLocked, lock_holder, wait_for_unlock

# ------------------------------------------------------------------------------------------
# Planning and execution
# ------------------------------------------------------------------------------------------
@dataclass
class Plan:
    """What a reproduce will do: runs to train (new or resumed) and evaluations to run; the
    rest is done already."""

    train: list[tuple[RunSpec, str]]  # (run, "new" | "resume")
    evaluate: list[tuple[RunSpec, str, int]]
    done_runs: list[RunSpec]
    done_evals: list[tuple[RunSpec, str, int]]
    busy: list[tuple[RunSpec, int]] = field(default_factory=list)  # (run, pid): trained by another process

    def evaluations_only(self) -> "Plan":
        """This plan without its trainings and the evaluations that wait for them: what the
        finished runs lack (``bevnav reproduce --eval-only``)."""
        done = set(self.done_runs)
        return dataclasses.replace(self, train=[], evaluate=[e for e in self.evaluate if e[0] in done])

    def summary(self) -> str:
        new = sum(1 for _, s in self.train if s == "new")
        busy = f", {len(self.busy)} busy (trained by another process: skipped)" if self.busy else ""
        return (f"{len(self.train)} runs to train ({new} new, {len(self.train) - new} resumed), "
                f"{len(self.done_runs)} done{busy}; {len(self.evaluate)} evaluations to run, "
                f"{len(self.done_evals)} done")


def plan(table: Table, rc: ReproduceConfig) -> Plan:
    """Compare what ``table`` needs with what is under ``rc.out``."""
    train, done_runs, busy, todo_ev, done_ev = [], [], [], [], []
    runs = table.runs(rc.seeds)
    states = {spec: check_run_dir(run_config(spec, rc)) for spec in runs}
    for spec in runs:
        pid = lock_holder(pathlib.Path(rc.out) / spec.name) if states[spec] != "done" else None
        if pid is not None:  # another reproduce (or bevnav train) has it: its evaluations wait for a rerun
            states[spec] = "busy"
            busy.append((spec, pid))
        else:
            (done_runs.append(spec) if states[spec] == "done" else train.append((spec, states[spec])))
    for spec, world, peds in table.evaluations(rc.seeds):
        if states[spec] == "busy":
            continue
        run_dir = pathlib.Path(rc.out) / spec.name
        ok = states[spec] == "done" and eval_done(run_dir, world, peds, rc)
        (done_ev if ok else todo_ev).append((spec, world, peds))
    train.sort(key=lambda t: t[1] != "resume")  # runs half done first, then seed-major (RunSpec.sort_key)
    return Plan(train, todo_ev, done_runs, done_ev, busy)


def check_ray_address(address: str, timeout: float = 3.0) -> None:
    """Fail fast, in one line, when nothing listens at a Ray address (``ray.init`` would retry
    for a long time). ``auto`` and ``local`` are left to Ray."""
    if address in ("auto", "local"):
        return
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise BevnavError(f"--ray-address: expected HOST:PORT or ray://HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise BevnavError(f"--ray-address: cannot reach a Ray cluster at {address} ({exc.strerror or exc})") from None


class Progress:
    """A line on the trainings in flight: step, budget and ETA from the rate since the last line."""

    def __init__(self, runs: dict[str, tuple[pathlib.Path, int]]):
        self.runs = runs  # name -> (run directory, step budget)
        self.last: dict[str, tuple[float, int]] = {}

    def line(self, names, now: float | None = None) -> str:
        now = time.time() if now is None else now
        parts, queued = [], 0
        for name in names:
            run_dir, budget = self.runs[name]
            step = logged_step(run_dir)
            if step is None:  # a task Ray has not started yet holds no lock on its run
                if lock_holder(run_dir) is None:
                    queued += 1
                else:
                    parts.append(f"{name} starting")
                continue
            part = f"{name} {step / 1000:.1f}k/{budget / 1000:g}k"
            if name in self.last and step > self.last[name][1]:
                t0, s0 = self.last[name]
                part += f" (ETA {(budget - step) * (now - t0) / (step - s0) / 3600:.1f} h)"
            self.last[name] = (now, step)
            parts.append(part)
        if queued:
            parts.append(f"{queued} queued")
        return "progress: " + ", ".join(parts)


@contextlib.contextmanager
def every(seconds: float, tick):
    """Call ``tick()`` every ``seconds`` from a daemon thread while the block runs: the progress
    lines of both executors, while the main thread runs jobs or waits on Ray (and keeps the
    signals)."""
    stop = threading.Event()

    def loop():
        while not stop.wait(seconds):
            tick()

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=5.0)


class JobsFailed(BevnavError):
    """Some of a plan's jobs failed; every other job ran to its end. ``results``: theirs."""

    def __init__(self, failures: list[str], results: list[dict]):
        super().__init__(f"{len(failures)} job{'s' if len(failures) > 1 else ''} failed "
                         f"(the others finished): {'; '.join(failures)}")
        self.failures, self.results = failures, results


def _eval_name(spec: RunSpec, world: str, peds: int) -> str:
    return f"eval job {spec.name} in {world}-p{peds}"


def _train_name(spec: RunSpec) -> str:
    return f"train job {spec.name}"


def _replaced_note(r: dict) -> str:
    """`` (replaces eval code X's SR 0.59: 0 episodes end otherwise)`` for a redone evaluation, else ``""``."""
    was = r.get("replaced")
    if not was:
        return ""
    sr = f"SR {was['sr']:.2f}" if isinstance(was.get("sr"), (int, float)) else "report"
    return f" (replaces eval code {was['eval_code'] or '?'}'s {sr}: {episodes_end(was['episodes_changed'])} otherwise)"


def episodes_end(n: int) -> str:
    """``"1 episode ends"``, ``"3 episodes end"``."""
    return f"{n} episode ends" if n == 1 else f"{n} episodes end"


def _failure(what: str, exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return f"{what}: {lines[-1] if lines else type(exc).__name__}"


def execute(p: Plan, rc: ReproduceConfig, executor: str = "ray", ray_address: str | None = None,
            num_cpus: int | None = None, log=print, progress_every: float = 600.0) -> list[dict]:
    """Run the plan's jobs; returns one result dict per training and per evaluation, in
    completion order (a run's own evaluations right after its training). A line on the
    trainings' progress is logged every ``progress_every`` seconds.

    A job that fails is logged and the others go on (one bad run does not stop a grid of
    trainings); at the end :class:`JobsFailed` names the failures and carries the results."""
    if executor not in ("ray", "serial"):
        raise BevnavError(f"executor: expected 'ray' or 'serial', got {executor!r}")
    train_cfgs = {spec: run_config(spec, rc).to_dict() for spec, _ in p.train}
    rc_dict = dataclasses.asdict(rc)
    total = len(p.train) + len(p.evaluate)
    if total == 0:
        return []
    # evaluations of runs trained here go into the run's own task; the rest stand alone
    settings = {spec: [] for spec in train_cfgs}
    alone = []
    for spec, world, peds in p.evaluate:
        if spec in settings:
            settings[spec].append((world, peds))
        else:
            alone.append((spec, world, peds))
    results, failures = [], []
    progress = Progress({spec.name: (pathlib.Path(cfg["out"]), rc.steps) for spec, cfg in train_cfgs.items()})

    def fail(what: str, exc: BaseException) -> None:
        if isinstance(exc, RunLocked):  # taken by another process since the plan was made: busy
            log(f"busy: {_failure(what, exc)} (skipped; the same command later does it)")
            return
        failures.append(_failure(what, exc))
        log(f"failed: {failures[-1]} (the other jobs go on)")

    def report(rs: list[dict] | dict) -> None:
        """A training's results (a list: its own and its evaluations') or one evaluation's."""
        for r in rs if isinstance(rs, list) else [{"job": "eval", **rs}]:
            results.append(r)
            what = (f"trained {r['run']} ({r['wall_s']:.0f} s)" if r["job"] == "train"
                    else f"evaluated {r['run']} in {r['setting']}: SR {r['sr']:.2f}" + _replaced_note(r))
            log(f"[{len(results)}/{total}] {what}")

    if executor == "serial":
        def attempt(what: str, job, *job_args) -> None:
            try:
                report(job(*job_args))
            except Exception as exc:  # noqa: BLE001 - any failure of one job: record it, go on
                fail(what, exc)

        for spec, world, peds in alone:
            attempt(_eval_name(spec, world, peds), eval_job, str(pathlib.Path(rc.out) / spec.name), world, peds,
                    rc_dict)
        for spec, cfg in train_cfgs.items():
            with every(progress_every, lambda name=spec.name: log(progress.line([name]))):
                attempt(_train_name(spec), train_and_eval_job, cfg, settings[spec], rc_dict)
    else:
        _execute_on_ray(alone, train_cfgs, settings, rc, report, fail, log, ray_address, num_cpus, progress,
                        progress_every)
    if failures:
        raise JobsFailed(failures, results)
    return results


def _execute_on_ray(alone, train_cfgs, settings, rc, report, fail, log, ray_address, num_cpus, progress,
                    progress_every) -> None:
    """:func:`execute`'s Ray path: start (or join) Ray, run the jobs, stop the Ray it started."""
    if ray_address:
        check_ray_address(ray_address)
        use_ray_token()  # before Ray reads its environment
    ray = _import_ray()
    started_here = not ray.is_initialized()
    if started_here:
        # "local": a Ray of our own even when a cluster runs on this machine (ray.init() would
        # join that one, and refuse num_cpus); --ray-address joins a cluster
        kw = {"address": ray_address} if ray_address else {"address": "local", "num_cpus": num_cpus or os.cpu_count()}
        try:
            ray.init(**kw, log_to_driver=False, include_dashboard=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            hint = (" (if the cluster uses token authentication, give this machine its token: "
                    "~/.ray/auth_token, RAY_AUTH_TOKEN or RAY_AUTH_TOKEN_PATH)") if ray_address else ""
            raise BevnavError(f"ray.init({kw}): {str(exc).splitlines()[0]}{hint}") from None
    try:
        _run_on_ray(ray, alone, train_cfgs, settings, rc, report, fail, log, progress, progress_every)
    finally:
        if started_here:
            ray.shutdown()


WAIT_POLL_S = 1.0  # seconds the Ray path blocks in ray.wait before Python (and Ctrl-C) gets a turn


def _run_on_ray(ray, alone, train_cfgs, settings, rc: ReproduceConfig, report, fail, log, progress: Progress,
                progress_every: float) -> None:
    """Submit the jobs as Ray tasks (stand-alone evaluations first: Ray hands out free CPUs in
    submission order), ``report`` each result as it comes; the trainings in flight are logged
    every ``progress_every`` seconds, as on the serial path."""
    rc_dict = dataclasses.asdict(rc)
    eval_task = ray.remote(num_cpus=1)(eval_job)
    train_task = ray.remote(num_cpus=1)(train_and_eval_job)
    pending, training = {}, {}  # ref -> what it is; ref -> run name, for the trainings
    for spec, world, peds in alone:
        ref = eval_task.remote(str(pathlib.Path(rc.out) / spec.name), world, peds, rc_dict)
        pending[ref] = _eval_name(spec, world, peds)
    for spec, cfg in train_cfgs.items():
        ref = train_task.remote(cfg, settings[spec], rc_dict)
        pending[ref], training[ref] = _train_name(spec), spec.name

    def tick() -> None:  # from every()'s thread; list(pending) copies the keys under the GIL
        names = [training[ref] for ref in list(pending) if ref in training]
        if names:
            log(progress.line(names))

    try:
        with every(progress_every, tick):
            while pending:
                # a short timeout, so that a Ctrl-C is answered within a second even where Ray's
                # wait does not look at signals (the loop comes back to Python, whose handler
                # raises KeyboardInterrupt); progress is logged by every()'s thread
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=WAIT_POLL_S)
                if not ready:
                    continue
                what = pending.pop(ready[0])
                try:
                    r = ray.get(ready[0])
                except ray.exceptions.RayError as exc:
                    fail(what, getattr(exc, "cause", None) or exc)
                    continue
                report(r)
    except KeyboardInterrupt:
        # Ctrl-C: cancelling raises KeyboardInterrupt inside each running task, and a training
        # writes its checkpoint on the way out (train's finally); wait for that before Ray stops
        log(f"interrupted: stopping {len(pending)} jobs; running trainings write their checkpoints first")
        for ref in pending:
            ray.cancel(ref)
        ray.wait(list(pending), num_returns=len(pending), timeout=600)
        # ray.shutdown kills the workers: make sure each training has left train(), checkpoint
        # written, whatever Ray said of the cancelled task (and past the wait's 600 s); the
        # run lock is held until then
        wait_for_unlock([pathlib.Path(rc.out) / name for ref, name in training.items() if ref in pending])
        raise


def use_ray_token() -> bool:
    """Send Ray's auth token when joining a cluster, if one is at hand; True when turned on.

    Ray >= 2.59 starts a cluster (``ray start --head``) with token authentication on, but a
    client sends the token only with ``RAY_AUTH_MODE=token``, off by default: joining fails with
    a bare "Failed to connect" (measured with Ray 2.60; even ``ray status`` fails). A client in
    token mode joins clusters without authentication too, so when ``RAY_AUTH_MODE`` is unset and a
    token is there (``RAY_AUTH_TOKEN``, ``RAY_AUTH_TOKEN_PATH`` or ``~/.ray/auth_token``, where
    ``ray start`` keeps it), token mode is turned on for this process.
    """
    env = os.environ
    if "RAY_AUTH_MODE" in env:
        return False
    token_file = pathlib.Path.home() / ".ray" / "auth_token"
    if env.get("RAY_AUTH_TOKEN") or env.get("RAY_AUTH_TOKEN_PATH") or token_file.exists():
        env["RAY_AUTH_MODE"] = "token"
        return True
    return False


def _import_ray():
    try:
        import ray
    except ImportError:
        raise BevnavError("Ray is not installed: pip install 'bevnav[ray]' (or use --serial)") from None
    return ray
