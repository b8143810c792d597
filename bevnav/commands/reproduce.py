"""``bevnav reproduce table1|table2|table3|all``: train every (method, seed) a table needs,
evaluate the table's settings, and write ``docs/results/<table>.md`` beside the paper's numbers
(``<out>/results/`` for runs outside the default ``--out``).
Several tables (``all``, or ``table1,table3``) are one plan: a run they share is trained once;
with all three, ``docs/results/summary.md`` gathers their success rates (the README's table)."""

from __future__ import annotations

import argparse
import os
import pathlib
import shlex
import sys

from bevnav.cli import UserError, add_spec_arguments, field_as_flag, require_positive
from bevnav.deadline import EXIT_TIME_LIMIT, interrupt_after
from bevnav.errors import BevnavError
from bevnav.reproduce import (ReproduceConfig, barn, execute, load_tables, merge_tables, plan, select_tables,
                              write_summary, write_table)
from bevnav.reproduce.cache import eval_paths
from bevnav.reproduce.estimate import eval_line, plan_estimate
from bevnav.reproduce.runner import JobsFailed, check_ray_address
from bevnav.robot.body import COLLISION_MODELS
from bevnav.task import HISTORY_FIELDS  # the past-cloud trial's EnvSpec fields

DEFAULT_OUT = "runs/reproduce"
#: the repo's copy of the 27 runs (config, logs, final policy, evaluation JSON; no checkpoints):
#: what ``make results`` reads on a fresh clone, where runs/ is empty
ARTIFACTS_OUT = "artifacts/runs/reproduce"
DEFAULT_RESULTS = "docs/results"  # the reports of DEFAULT_OUT's (or ARTIFACTS_OUT's) runs, which the README quotes

HELP = "re-run the paper's tables (train all methods x seeds on Ray, evaluate, write Markdown)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from bevnav.rl.methods import SCALES

    p.add_argument("table", help="table1 (no pedestrians), table2 (lobby, 5-20 pedestrians), table3 (K = 0..3), "
                                 "a comma-separated list of them, or all (the three in one plan: shared runs "
                                 "trained once, seed 0 of everything before seed 1 of anything); barn: the "
                                 "finished runs' final policies, DWA and the goal-seeker on BARN worlds 0-199 "
                                 "(footprint collisions; barn.md), training nothing")
    p.add_argument("--seeds", type=int, default=3, help="training seeds per method (default 3)")
    p.add_argument("--preset", default="cpu", choices=list(SCALES), help="network sizes (default cpu)")
    p.add_argument("--steps", type=int, default=200_000, help="env steps per training run (default 200000)")
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes per setting (default 100)")
    p.add_argument("--episode-seed", type=int, default=0, help="seed of the fixed evaluation episode set")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"where the runs go (default {DEFAULT_OUT})")
    p.add_argument("--results", default=None,
                   help=f"where the Markdown tables go (default {DEFAULT_RESULTS} for the runs in {DEFAULT_OUT}, "
                        "else <out>/results: a trial with its own --out leaves the repo's reports alone)")
    p.add_argument("--methods", default=None,
                   help="train and evaluate only these methods, comma-separated (default: all); "
                        "the reports keep every row of their table")
    p.add_argument("--num-envs", type=int, default=4, help="envs per training run (default 4)")
    p.add_argument("--device", default="cpu", help="cpu or cuda for training and evaluation (default cpu)")
    p.add_argument("--pool", default=None, choices=["max", "flatten"],
                   help="BEV latent pooling of the runs (default flatten; max is the paper's, see docs/perception.md)")
    # a trial beyond the paper, with its own --out: the runs see past clouds (bevnav.task.EnvSpec's flags)
    add_spec_arguments(p, HISTORY_FIELDS)
    p.add_argument("--collision", default="disc", choices=list(COLLISION_MODELS),
                   help="collision model of the evaluations: the env's 0.3 m disc (default) or the P3-DX "
                        "footprint (writes <table>-footprint.md; the runs train with the disc either way)")
    p.add_argument("--ray-address", default=None, help="join this Ray cluster (default: start Ray locally)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray (default: all)")
    p.add_argument("--serial", action="store_true", help="no Ray: run the jobs one after another here")
    p.add_argument("--time-limit", type=float, default=None, metavar="HOURS",
                   help="stop as Ctrl-C would after this many hours (running trainings write their checkpoints; "
                        "exit code 124; the same command continues), e.g. inside a cluster job's limit")
    p.add_argument("--dry-run", action="store_true",
                   help="print what would be trained and evaluated, then stop; each training's hours are "
                        "estimated from the env steps/s logged under --out (a planning figure, not a benchmark)")
    p.add_argument("--worlds", default="0-199", help="with barn: BARN world ids (default 0-199, e.g. 0-49)")
    p.add_argument("--report-only", action="store_true", help="write the Markdown from what is done, train nothing")
    p.add_argument("--eval-only", action="store_true",
                   help="run the evaluations of the finished runs that lack them (e.g. after a new --collision), "
                        "train nothing, then write the Markdown")
    p.add_argument("--same-code", action="store_true",
                   help="count an evaluation as done only if this copy's evaluation code wrote it (the fingerprint of "
                        "the simulator, encoders and agent, bevnav.machine.eval_code; commits that touch only "
                        "reports or docs keep it); "
                        "with --eval-only, re-run the others so every number of the tables shares one float "
                        "rounding (see docs/experiments.md, 'How far float rounding moves an evaluation')")


def run(args: argparse.Namespace) -> int:
    import dataclasses

    require_positive(args, "seeds", "episodes", "num_cpus")
    if args.table.strip() == "barn":
        return run_barn(args)
    tables = full_tables = select_tables(args.table)  # the reports keep every row
    results = args.results or results_dir(args.out)
    if wanted := methods_arg(args):
        tables = [dataclasses.replace(t, rows=[r for r in t.rows if r.method in wanted]) for t in tables]
        tables = [t for t in tables if t.rows]
        if not tables:
            raise UserError(f"--methods: {args.table} has no rows for {', '.join(wanted)}")
    table = merge_tables(tables)
    rc = ReproduceConfig(out=args.out, seeds=args.seeds, preset=args.preset, steps=args.steps,
                         episodes=args.episodes, episode_seed=args.episode_seed, device=args.device,
                         collision=args.collision, same_code=args.same_code)
    rc.train["num_envs"] = args.num_envs
    if args.pool:
        rc.sac["pool"] = args.pool
    history = {k: getattr(args, k) for k in HISTORY_FIELDS if getattr(args, k) is not None}
    if args.cloud_history:
        check_history_trial(args, table, history)
        rc.train.update(history)
    p = plan(table, rc)
    if args.eval_only:
        p = p.evaluations_only()
    print(f"bevnav reproduce {table.name}: {p.summary()}")
    if args.dry_run:
        at_once = 1 if args.serial else None if args.ray_address else args.num_cpus or os.cpu_count()
        print_dry_run(p, rc, parallel=at_once, training=not args.eval_only)
        return 0
    failed = None  # some jobs failed, the others ran to their end: their results still go in the reports
    if args.ray_address and not (args.report_only or args.serial):
        check_ray_address(args.ray_address)  # also with nothing left to run: a wrong address says so
    if not args.report_only:
        with interrupt_after(args.time_limit) as deadline:
            try:
                execute(p, rc, executor="serial" if args.serial else "ray", ray_address=args.ray_address,
                        num_cpus=args.num_cpus)
            except JobsFailed as exc:
                failed = exc
                print(f"bevnav reproduce: error: {failed}", file=sys.stderr)
        if deadline.expired:
            print(deadline.message("bevnav reproduce"))
            return EXIT_TIME_LIMIT
    if p.busy and not args.report_only:
        print(f"bevnav reproduce: {', '.join(spec.name for spec, _ in p.busy)} trained by another process: "
              "run the same command again when it is done, for their evaluations")
    # every row of each table goes into its report, whatever --methods trained this time (rows
    # without runs show "–"), so a partial reproduce never drops the other methods' results
    command = "bevnav reproduce " + " ".join(shlex.quote(a) for a in table_command(args.argv))
    for t in full_tables:
        print(f"wrote {write_table(t, rc, results, command)}")
    if len(full_tables) == len(load_tables()):  # every table: the README's summary of them
        print(f"wrote {write_summary(full_tables, rc, results, command)}")
    return 1 if failed else 0


def methods_arg(args: argparse.Namespace) -> list[str] | None:
    """``--methods`` as a list (None: all); an unknown method is a :class:`UserError`."""
    from bevnav.rl.methods import METHODS

    if not args.methods:
        return None
    wanted = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [m for m in wanted if m not in METHODS]
    if bad:
        raise UserError(f"--methods: unknown method {bad[0]!r} (choose from {', '.join(METHODS)})")
    return wanted


def run_barn(args: argparse.Namespace) -> int:
    """``bevnav reproduce barn``: the runs' final policies (and the planners) on BARN worlds 0-199."""
    command = "bevnav reproduce " + " ".join(shlex.quote(a) for a in table_command(args.argv))
    workers = 1 if args.serial else args.num_cpus or os.cpu_count() or 1
    return barn.run(args.out, args.seeds, args.results or results_dir(args.out), command,
                    methods=methods_arg(args), report_only=args.report_only, workers=workers, worlds=args.worlds)


def check_history_trial(args: argparse.Namespace, table, history: dict) -> None:
    """A ``--cloud-history`` reproduce is a trial beside the paper's runs, never among them: it
    needs its own ``--out`` and point-cloud methods only (:class:`UserError` otherwise)."""
    from bevnav.rl.methods import METHODS
    from bevnav.runs import make_config

    try:  # the ranges every run's TrainConfig checks
        make_config(**history)
    except BevnavError as exc:
        raise field_as_flag(exc, args) from None
    if pathlib.Path(args.out).resolve() == pathlib.Path(DEFAULT_OUT).resolve():
        raise UserError(f"--cloud-history: a trial beyond the paper; give it its own --out ({DEFAULT_OUT} holds "
                        "the paper's configuration), e.g. --out runs/memory")
    depth = sorted({r.method for r in table.rows if METHODS[r.method]["encoder"] == "depth"})
    if depth:
        raise UserError(f"--cloud-history: {', '.join(depth)} see depth images, not clouds; choose point-cloud "
                        "methods with --methods, e.g. --methods bevnav")


def _repo_runs(out: str) -> bool:
    """Whether ``out`` holds the repo's runs: :data:`DEFAULT_OUT` or its copy :data:`ARTIFACTS_OUT`."""
    return pathlib.Path(out).resolve() in (pathlib.Path(DEFAULT_OUT).resolve(), pathlib.Path(ARTIFACTS_OUT).resolve())


def results_dir(out: str) -> str:
    """Where the reports of the runs in ``out`` go without ``--results``: :data:`DEFAULT_RESULTS`
    for the repo's runs (:data:`DEFAULT_OUT`, :data:`ARTIFACTS_OUT`), beside the runs for any other ``out``."""
    return DEFAULT_RESULTS if _repo_runs(out) else str(pathlib.Path(out) / "results")


def print_dry_run(p, rc, parallel: int | None, training: bool = True) -> None:
    """What a plan would train (with each run's estimated hours, :mod:`bevnav.reproduce.estimate`)
    and evaluate, then the totals; ``parallel``: trainings at once (None: unknown, a cluster);
    ``training=False`` (``--eval-only``): the evaluations alone."""
    pe = plan_estimate(p, rc)
    pids = dict(p.busy)
    for (spec, state), step, e in zip(pe.left, pe.steps, pe.estimates):
        logged = f"; logged to {step / 1000:.1f}k of {rc.steps / 1000:g}k" if step else ""
        eta = f"; about {e.hours:.1f} h at {e.rate:.1f} steps/s" if e.rate else ""
        if state == "busy":
            print(f"  busy  {spec.name} (trained by pid {pids[spec] or '?'}{logged}{eta}{e.machine_note}; "
                  "its evaluations wait for a rerun)")
        else:
            borrowed = f" (as {e.source})" if e.rate and e.source != spec.name else ""
            print(f"  train {spec.name} ({state}{logged}{eta}{borrowed}{e.machine_note})")
    for spec, world, peds in p.evaluate:
        print(f"  eval  {spec.name} in {world}-p{peds}")
    if training:
        for line in pe.lines(rc.seeds, parallel):
            print(line)
    stems = [eval_paths(pathlib.Path(rc.out) / spec.name, world, peds, rc.collision)[0].stem
             for spec, world, peds in p.evaluate]
    if (line := eval_line(stems, pathlib.Path(rc.out), parallel)) is not None:
        print(line)


def table_command(argv: list[str]) -> list[str]:
    """``argv`` as the command that reproduces the whole table: without ``--methods`` (the report
    has every row), ``--report-only``, ``--eval-only``, ``--same-code``, ``--dry-run``, ``--results``
    (where the reports go, not how the runs were made) and an ``--out`` of the repo's runs (so the
    reports written from :data:`ARTIFACTS_OUT` are the ones written from :data:`DEFAULT_OUT`)."""
    dropped = ("--report-only", "--eval-only", "--same-code", "--dry-run")
    out, i = [], 0
    while i < len(argv):
        flag, eq, value = argv[i].partition("=")
        takes_value = flag in ("--methods", "--results", "--out") and not eq  # the value is the next word
        if takes_value:
            value = argv[i + 1] if i + 1 < len(argv) else ""
        if not (flag in ("--methods", "--results") or (flag == "--out" and _repo_runs(value)) or argv[i] in dropped):
            out += argv[i:i + 2] if takes_value else [argv[i]]
        i += 2 if takes_value else 1
    return out
