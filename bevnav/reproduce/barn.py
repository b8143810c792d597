"""``bevnav reproduce barn``: the reproduce runs' final policies on BARN's 200 worlds.

Every run the three tables train (9 configurations x ``--seeds``), the shipped policy and the
two planners (DWA, the goal-seeker) play BARN worlds 0-199 as ``bevnav eval POLICY --benchmark
barn`` does (:func:`bevnav.worldsets.evaluate_worlds`: one fixed episode per world, the
challenge's start, goal and 100 s, our P3-DX with its footprint as the collision model and the
policy's own sensor). Each report is written once to ``RUN/eval/barn.json`` (the planners' and
the shipped policy's to ``OUT/<name>/eval/barn.json``) and reused after; the table,
``barn.md`` beside the paper's tables, gives per configuration the SR and BARN score of each
seed, their mean and spread, and the collision and timeout rates. The jobs are independent
single-thread evaluations (about 1.5 minutes each here), run by a process pool.
"""

from __future__ import annotations

import concurrent.futures as futures
import json
import multiprocessing
import pathlib
import statistics
import sys
from dataclasses import dataclass

from bevnav.atomic import atomic_write_text
from bevnav.reproduce.tables import RunSpec, load_tables, merge_tables

#: the reference rows beside the runs, each its own source: a planner's name
#: (:func:`bevnav.evaluate.open_any_policy`) or "pretrained", the shipped policy's file (in the job)
BASELINES = ("pretrained", "dwa", "goal-seeker")
BASELINE_TITLES = {"pretrained": "shipped policy (bevnav, Square-World)", "dwa": "DWA (the classical baseline)",
                   "goal-seeker": "goal-seeker (floor)"}


@dataclass(frozen=True)
class BarnJob:
    """One evaluation: ``source`` (a policy file or a planner's name) into ``report``."""

    name: str
    source: str
    report: pathlib.Path


def report_path(out: pathlib.Path, name: str) -> pathlib.Path:
    return out / name / "eval" / "barn.json"


def barn_runs(seeds: int, methods: list[str] | None = None) -> list[RunSpec]:
    """The runs of Tables 1-3 (each once), method first, optionally only ``methods``'."""
    runs = merge_tables(list(load_tables().values())).runs(seeds)
    return sorted((r for r in runs if methods is None or r.method in methods), key=RunSpec.method_key)


def jobs(out: pathlib.Path, runs: list[RunSpec], baselines: bool = True) -> list[BarnJob]:
    """Every evaluation of the table, done or not: the runs', then the baselines'."""
    todo = [BarnJob(r.name, str(out / r.name / "policy.pt"), report_path(out, r.name)) for r in runs]
    if baselines:
        todo += [BarnJob(n, n, report_path(out, n)) for n in BASELINES]
    return todo


def missing_policy(job: BarnJob) -> bool:
    return job.source.endswith(".pt") and not pathlib.Path(job.source).exists()


def barn_job(source: str, report: str, worlds: list[int]) -> str:
    """Evaluate ``source`` on BARN's ``worlds`` and write its report atomically; a pool task."""
    # torch and numba load only after _worker_threads has set the task's threads (WORKER_ENV)
    from bevnav.reproduce.jobs import _worker_threads

    _worker_threads()
    import torch

    from bevnav.pretrained import pretrained_path
    from bevnav.worldsets import evaluate_worlds

    torch.set_num_threads(1)
    if source == "pretrained":
        source = str(pretrained_path())
    result = evaluate_worlds(source, "barn", worlds, collision="footprint")
    path = pathlib.Path(report)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(result, indent=1) + "\n")
    return report


def done(job: BarnJob, worlds: list[int]) -> bool:
    """Whether ``job``'s report is there, played exactly ``worlds`` and is newer than its policy
    file (a run trained again is evaluated again)."""
    try:
        same = json.loads(job.report.read_text())["worlds"] == list(worlds)
        policy = pathlib.Path(job.source)
        return same and not (policy.exists() and policy.stat().st_mtime > job.report.stat().st_mtime)
    except (OSError, ValueError, KeyError):
        return False


def evaluate(todo: list[BarnJob], worlds: list[int], workers: int, progress: bool = True) -> list[str]:
    """Run the jobs of ``todo`` not :func:`done`, ``workers`` at once (1: here, in this
    process); returns the names of those skipped for a missing policy file."""
    skipped = [j.name for j in todo if missing_policy(j)]
    left = [j for j in todo if not done(j, worlds) and not missing_policy(j)]
    if not left:
        return skipped
    from tqdm import tqdm

    bar = tqdm(total=len(left), desc="barn", unit="policy", disable=not progress)
    if workers <= 1:
        for j in left:
            barn_job(j.source, str(j.report), worlds)
            bar.update(1)
    else:  # spawn: a fresh interpreter per worker, so each sets its one thread before numba starts
        with futures.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            for f in futures.as_completed([pool.submit(barn_job, j.source, str(j.report), worlds) for j in left]):
                f.result()
                bar.update(1)
    bar.close()
    return skipped


def _read(path: pathlib.Path) -> dict | None:
    try:
        return json.loads(path.read_text())["metrics"]
    except (OSError, ValueError, KeyError):
        return None


def _spread(values: list[float], digits: int) -> str:
    if not values:
        return "–"
    mean = f"{statistics.fmean(values):.{digits}f}"
    if len(values) == 1:
        return mean
    each = ", ".join(f"{v:.{digits}f}" for v in values)
    return f"{mean} ± {statistics.stdev(values):.{digits}f} ({each})"


def _label(spec: RunSpec) -> str:
    return spec.method if spec.k is None else f"{spec.method} K = {spec.k}"


def table_lines(out: pathlib.Path, runs: list[RunSpec]) -> list[str]:
    """The Markdown rows: one per configuration (its seeds' reports), then the baselines."""
    lines = ["| policy | seeds | SR | BARN score | collision rate | timeout rate |",
             "| --- | --- | --- | --- | --- | --- |"]
    configs: dict[str, list[RunSpec]] = {}
    for r in runs:
        configs.setdefault(_label(r), []).append(r)
    rows = [(label, [m for s in specs if (m := _read(report_path(out, s.name)))]) for label, specs in configs.items()]
    rows += [(BASELINE_TITLES[n], [m] if (m := _read(report_path(out, n))) else []) for n in BASELINES]
    for label, ms in rows:
        seeds = str(len(ms)) if label in configs else "–"
        lines.append(f"| {label} | {seeds} | {_spread([m['sr'] for m in ms], 2)} | {_spread([m['score'] for m in ms], 3)} "
                     f"| {_spread([m['collision_rate'] for m in ms], 2)} | {_spread([m['timeout_rate'] for m in ms], 2)} |")
    return lines


def write_report(out: pathlib.Path, runs: list[RunSpec], results: pathlib.Path, command: str,
                 worlds: str = "0-199") -> pathlib.Path:
    """``results/barn.md`` from the reports under ``out``."""
    text = "\n".join([
        f"# BARN worlds {worlds}: the reproduce runs' final policies",
        "",
        "The final policies of `bevnav reproduce`'s runs (trained in Square-World) on BARN's worlds",
        f"{worlds} (those that ship with bevnav: 0-199), one fixed episode each (the challenge's start,",
        "goal and 100 s); our P3-DX with its footprint as the collision model and the D435 (the",
        "challenge's robot is a Jackal). SR and BARN score (success x optimal time / clip(time, 2x,",
        "8x optimal time), at most 0.5): mean ± standard deviation over seeds (each seed's value).",
        "Every report: `<run>/eval/barn.json`.",
        "",
        f"Command: `{command}`",
        "",
        *table_lines(out, runs),
        "",
    ])
    results.mkdir(parents=True, exist_ok=True)
    path = results / "barn.md"
    atomic_write_text(path, text)
    return path


def run(out: str, seeds: int, results: str, command: str, methods: list[str] | None = None,
        report_only: bool = False, workers: int = 1, worlds: str = "0-199", baselines: bool = True) -> int:
    """``bevnav reproduce barn``: evaluate what is missing on BARN's ``worlds`` (unless
    ``report_only``), then write the table."""
    from bevnav.worldsets import parse_worlds

    out_dir = pathlib.Path(out)
    ids = parse_worlds(worlds)
    runs = barn_runs(seeds, methods)
    todo = jobs(out_dir, runs, baselines)
    print(f"bevnav reproduce barn: {len(todo)} policies, {sum(done(j, ids) for j in todo)} evaluated on worlds {worlds}")
    if not report_only:
        skipped = evaluate(todo, ids, workers, progress=sys.stderr.isatty())
        if skipped:
            print(f"bevnav reproduce barn: no policy file for {', '.join(skipped)} under {out} (the repo's "
                  "runs are in artifacts/runs/reproduce, their policies on the `policies` branch: make policies, "
                  "then --out artifacts/runs/reproduce)", file=sys.stderr)
    print(f"wrote {write_report(out_dir, runs, pathlib.Path(results), command, worlds)}")
    return 0
