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
import json
import os
import pathlib
import socket
import threading
import time
from dataclasses import dataclass, field

from bevnav.errors import BevnavError
from bevnav.reproduce.tables import RunSpec, Table
from bevnav.runlock import RunLocked, lock_holder, wait_for_unlock

#: what each job sets before its first numba/torch import: one thread per task, so the cores go
#: to parallel tasks (set in the job, not as a Ray runtime_env, which costs seconds per worker)
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass
class ReproduceConfig:
    """What `bevnav reproduce` trains and evaluates; shared by every run of a table.

    ``train`` holds :class:`bevnav.runs.TrainConfig` fields and ``sac`` SACConfig fields that
    override the defaults (tests use tiny ones). The defaults match the long runs (docs/experiments.md):
    4 envs, 0.5 updates per env step, one thread, and ``bevnav train``'s ``tuned`` recipe
    (:data:`bevnav.runs.RECIPES`): the training reward weighting (0.5, 10) and flattened BEV
    pooling (``pool="flatten"``: with the paper's max pool the ``cpu`` preset learns no obstacle
    avoidance, docs/perception.md "Pooling"; ``--pool max`` restores it). Written out here, not
    read from there: a finished run is reused only while its config matches these values.
    """

    out: str = "runs/reproduce"
    seeds: int = 3
    preset: str = "cpu"
    steps: int = 200_000
    episodes: int = 100  # evaluation episodes per setting (the paper: 100)
    episode_seed: int = 0  # seed of the fixed evaluation episode set
    eval_envs: int = 10
    eval_max_steps: int = 500  # evaluation episode limit (the training one: train["max_steps"], 500)
    device: str = "cpu"
    collision: str = "disc"  # the evaluations' collision model (bevnav.sim.world.COLLISION_MODELS)
    same_code: bool = False  # an evaluation counts as done only if this code version wrote it
    train: dict = field(default_factory=lambda: {"num_envs": 4, "updates_per_step": 0.5, "threads": 1,
                                                 "velocity_weight": 0.5, "progress_weight": 10.0})
    sac: dict = field(default_factory=lambda: {"pool": "flatten"})


def run_config(spec: RunSpec, rc: ReproduceConfig):
    """The :class:`TrainConfig` of one run: ``spec``'s method, seed and K in Square-World."""
    from bevnav.runs import make_config

    sac = dict(rc.sac)
    if spec.k is not None:
        sac["k"] = spec.k
    return make_config(spec.method, rc.preset, world="square", pedestrians=0, steps=rc.steps, seed=spec.seed,
                       out=str(pathlib.Path(rc.out) / spec.name), device=rc.device,
                       **{"sac_overrides": sac, **rc.train})


# ------------------------------------------------------------------------------------------
# What is done already
# ------------------------------------------------------------------------------------------
def _comparable(d: dict) -> dict:
    """A config dict without the fields that may change between invocations of one run."""
    d = {k: v for k, v in d.items() if k not in ("out", "steps", "device", "threads")}
    return json.loads(json.dumps(d))  # tuples -> lists, as read back from TOML / JSON


def check_run_dir(cfg) -> str:
    """``"done"``, ``"resume"`` (a checkpoint exists) or ``"new"`` for the run at ``cfg.out``.

    A run directory trained with another configuration raises :class:`BevnavError` (a
    different method or K must not be mixed into a table)."""
    from bevnav.runs import read_config

    out = pathlib.Path(cfg.out)
    if not (out / "config.toml").exists():
        return "new"
    old = read_config(out)
    a, b = _comparable(old.to_dict()), _comparable(cfg.to_dict())
    if a != b:
        key = next(k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k))
        raise BevnavError(f"{out}: trained with {key} = {a.get(key)!r}, this reproduce asks for {b.get(key)!r} "
                          "(use another --out or remove the run)")
    done = out / "done.json"
    if done.exists() and json.loads(done.read_text()).get("step", -1) >= cfg.steps:
        return "done"
    return "resume" if (out / "checkpoint.pt").exists() else "new"


def eval_paths(run_dir: pathlib.Path, world: str, pedestrians: int,
               collision: str = "disc") -> tuple[pathlib.Path, pathlib.Path]:
    """``eval/<world>-p<N>.json`` and its ``.png`` (``-footprint`` before the suffix for that
    collision model, so evaluations under both models sit side by side)."""
    stem = f"{world}-p{pedestrians}" + ("" if collision == "disc" else f"-{collision}")
    return run_dir / "eval" / f"{stem}.json", run_dir / "eval" / f"{stem}.png"


def eval_done(run_dir: pathlib.Path, world: str, pedestrians: int, rc: ReproduceConfig) -> bool:
    """True when the evaluation's JSON exists for the run's final policy and this episode set
    (with ``rc.same_code``: and was written by this code version, :func:`same_code`)."""
    path, _ = eval_paths(run_dir, world, pedestrians, rc.collision)
    done = run_dir / "done.json"
    if not (path.exists() and done.exists()):
        return False
    try:
        r = json.loads(path.read_text())
    except json.JSONDecodeError:
        return False
    return r.get("policy_step") == json.loads(done.read_text()).get("step") and reusable(r, rc)


def reusable(report: dict, rc: ReproduceConfig) -> bool:
    """Whether an evaluation report can stand for ``rc``'s: played on its episode set
    (:func:`same_episode_set`) and, with ``rc.same_code``, written by this code (:func:`same_code`)."""
    return same_episode_set(report, rc) and (not rc.same_code or same_code(report))


def report_eval_code(report: dict) -> str | None:
    """The evaluation code (:func:`bevnav.machine.eval_code`) that wrote an evaluation report: its
    ``eval_code``, or for a report from before they carried one, that of the commit its ``code``
    names (None: not recorded, uncommitted changes, or a commit this checkout lacks)."""
    from bevnav.machine import eval_code_at

    if report.get("eval_code"):
        return report["eval_code"]
    commit = report_commit(report)
    return None if commit is None or commit.endswith("+dirty") else eval_code_at(commit)


def report_commit(report: dict) -> str | None:
    """The commit an evaluation report's ``code`` names (``"bevnav 0.1.0 git <commit>[+dirty]"``), or None."""
    code = report.get("code") or ""
    return code.split(" git ", 1)[1] if " git " in code else None


def same_code(report: dict) -> bool:
    """Whether this copy's evaluation code wrote an evaluation report (:func:`report_eval_code`,
    and the same torch where the report names one).

    The same policy and episodes give the same report for one evaluation code, but a change that
    only moves float rounding in an encoder flips a few episodes (docs/experiments.md, "How far
    float rounding moves an evaluation"); re-evaluating every run with one code (``--same-code``)
    gives a table one rounding. Commits that touch none of :data:`bevnav.machine.EVAL_CODE`
    (reports, docs, commands) keep their evaluations. A report from before reports named their
    code never matches."""
    import torch

    from bevnav.machine import eval_code

    return report_eval_code(report) == eval_code() and report.get("torch", torch.__version__) == torch.__version__


def same_episode_set(report: dict, rc: ReproduceConfig) -> bool:
    """Whether an evaluation report was played on ``rc``'s fixed episode set (by this code's
    definition of one: :data:`~bevnav.evaluate.EPISODE_SET_VERSION`)."""
    from bevnav.evaluate import EPISODE_SET_VERSION

    return (report.get("num_episodes"), report.get("episodes_seed"), report.get("num_envs"),
            report.get("max_steps"), report.get("episode_set_version"), report.get("collision_model", "disc")) == (
        rc.episodes, rc.episode_seed, rc.eval_envs, rc.eval_max_steps, EPISODE_SET_VERSION, rc.collision)


# ------------------------------------------------------------------------------------------
# The jobs (plain functions: Ray runs them as tasks, the serial executor calls them)
# ------------------------------------------------------------------------------------------
def train_job(cfg_dict: dict) -> dict:
    """Train (or resume) one run to its step budget and mark it done."""
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)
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
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)
    import torch

    from bevnav.analysis.figures import plot_trajectories
    from bevnav.evaluate import evaluate_policy

    torch.set_num_threads(1)
    rc = ReproduceConfig(**rc_dict)
    run = pathlib.Path(run_dir)
    t0 = time.time()
    report, eps, _, cfg = evaluate_policy(run / "policy.pt", world=world, pedestrians=pedestrians,
                                          episodes=rc.episodes, seed=rc.episode_seed, num_envs=rc.eval_envs,
                                          max_steps=rc.eval_max_steps, device=rc.device, collision=rc.collision)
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
    from bevnav.evaluate import SCRIPTED, evaluate_policy

    path, _ = eval_paths(pathlib.Path(rc.out) / SCRIPTED, world, pedestrians, rc.collision)
    if path.exists():
        r = json.loads(path.read_text())
        if reusable(r, rc):
            return r
    t0 = time.time()
    report, *_ = evaluate_policy(SCRIPTED, world=world, pedestrians=pedestrians, episodes=rc.episodes,
                                 seed=rc.episode_seed, num_envs=rc.eval_envs, max_steps=rc.eval_max_steps,
                                 collision=rc.collision)
    save_report(path, report, rc, time.time() - t0)
    return report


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


def logged_step(run_dir: pathlib.Path) -> int | None:
    """The last env step a run wrote to its ``losses.csv``; None before its first row."""
    try:
        with (run_dir / "losses.csv").open("rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            last = f.read().decode(errors="replace").strip().splitlines()[-1]
        return int(float(last.split(",")[0]))
    except (OSError, ValueError, IndexError):  # no file yet, or only the header
        return None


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
