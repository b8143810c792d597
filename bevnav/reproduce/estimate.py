"""How long a plan's trainings will take, from the rates its runs have logged.

Every ``bevnav train`` run logs its env steps per second to ``losses.csv`` (``env_steps_per_s``,
one row per log interval). A run to resume is estimated from its own recent rows; a new run
from the recent rows of the other seeds of its configuration (``bevnav-k1-s0`` for
``bevnav-k1-s2``), else of its method's other configurations, else of the methods with the same
encoder and auxiliary losses (sac-b for drq-b: the same passes through the same networks); with
none, it has no estimate.
The rates are what the machine that logged them gave at the time, with whatever else ran beside
them: a figure for planning (``bevnav reproduce --dry-run``), not a benchmark. Runs started since
``machines.csv`` existed say which machine that was (:func:`logged_here`); an estimate says when
its rate came from another machine or one not recorded.
Evaluations are estimated the same way, from the wall seconds their reports log (``wall_s``):
the median of the same setting's, else of all (:func:`eval_line`).
"""

from __future__ import annotations

import csv
import json
import os
import pathlib
import re
import statistics
from dataclasses import dataclass

from bevnav.machine import cpu_model
from bevnav.reproduce.cache import logged_step
from bevnav.reproduce.tables import RunSpec

RECENT_ROWS = 20  # log rows (1,000 env steps each by default) a rate is the median of


def _number(text, kind=float):
    try:
        return kind(float(text))
    except (TypeError, ValueError):  # a field cut short by an interrupted write
        return None


def _log_rows(run_dir: pathlib.Path) -> list[tuple[int | None, bool, float | None]] | None:
    """``(step, updating, env steps/s)`` of each row of a run's ``losses.csv`` (a field an
    interrupted write cut short is None; ``updating`` is False in the warm-up, which only steps
    the envs); None without the file."""
    try:
        with (run_dir / "losses.csv").open(newline="") as f:
            return [(_number(r.get("step"), int), r.get("updates") not in (None, "", "0"),
                     _number(r.get("env_steps_per_s"))) for r in csv.DictReader(f)]
    except OSError:
        return None


def recent_rate(run_dir: pathlib.Path, rows: int = RECENT_ROWS) -> float | None:
    """Median env steps/s of a run's last ``rows`` logged rows (0: all); None without a row after warm-up.

    Rows without updates yet (the warm-up) are left out; the median also shrugs off the odd row
    a resume's replay refill inflates.
    """
    logged = [rate for _, updating, rate in _log_rows(run_dir) or [] if updating]
    rates = [x for x in (logged[-rows:] if rows else logged) if x is not None and x > 0]
    return statistics.median(rates) if rates else None


def logged_hours(run_dir: pathlib.Path) -> float | None:
    """Hours of training a run's ``losses.csv`` accounts for: each row's env steps over the rate
    it logged, summed over every row (warm-up and resumed stretches included); None without a row.

    The time of the periodic evaluations between rows is in the rate, so this is the run's wall
    time up to its last row, less what was lost to interruptions.
    """
    seconds, last, counted = 0.0, 0, False
    for step, _, rate in _log_rows(run_dir) or []:
        if step is None or rate is None:
            continue
        if step > last and rate > 0:
            seconds += (step - last) / rate
            counted = True
        last = max(last, step)
    return seconds / 3600 if counted else None


def median_rate(run_dir: pathlib.Path) -> float | None:
    """Median env steps/s over all of a run's logged rows after warm-up; None without one."""
    return recent_rate(run_dir, rows=0)


def run_machines(run_dir: pathlib.Path) -> list[str]:
    """The CPUs a run was started or resumed on (``machines.csv``: model and instruction set,
    e.g. ``AMD EPYC AVX2``), each once, in order; empty without a record."""
    try:
        with (run_dir / "machines.csv").open(newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError:
        return []
    return list(dict.fromkeys(" ".join(x for x in (r.get("cpu"), r.get("cpu_capability")) if x) for r in rows))


def logged_here(run_dir: pathlib.Path) -> bool | None:
    """Whether a run's latest start (``machines.csv``'s last row) was on a machine like this one
    (the same CPU model and core count); None when the run has no record of it."""
    try:
        with (run_dir / "machines.csv").open(newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError:
        return None
    if not rows:
        return None
    return rows[-1].get("cpu") == cpu_model() and rows[-1].get("cpus") == str(os.cpu_count())


@dataclass(frozen=True)
class Estimate:
    """One training of a plan: steps left, the rate they are expected at, and where it came from
    (``source``: the run itself or the runs it was borrowed from; None when nothing was logged;
    ``here``: True when every source run last ran on a machine like this one, False when one ran
    on another, None when one has no record of it)."""

    spec: RunSpec
    steps_left: int
    rate: float | None
    source: str | None
    here: bool | None = None

    @property
    def machine_note(self) -> str:
        """``""``, or what the dry run says of a rate logged elsewhere or by an unrecorded machine."""
        if self.rate is None or self.here is True:
            return ""
        return "; rate logged on another machine" if self.here is False else "; rate's machine not recorded"

    @property
    def hours(self) -> float | None:
        return None if self.rate is None else self.steps_left / self.rate / 3600


def configuration_name(name: str) -> str:
    """A run's name without its seed: ``bevnav-k1-s2`` -> ``bevnav-k1``."""
    return re.sub(r"-s\d+$", "", name)


def _method(name: str) -> str:
    """A run's method: ``bevnav-k1-s2`` -> ``bevnav``, ``sac-b-s0`` -> ``sac-b``."""
    return re.sub(r"(-k\d+)?-s\d+$", "", name)


def _cost_twins(name: str) -> tuple | None:
    """What a run's cost depends on: its method's encoder, auxiliary losses and frame stack
    (``drq-b-s0`` and ``sac-b-s1`` alike); None for a name that is no method's."""
    from bevnav.rl.methods import METHODS  # here, not at the top: the planner's imports stay light

    m = METHODS.get(_method(name))
    return None if m is None else (m["encoder"], tuple(m.get("aux", ())), m.get("frame_stack", 1))


def estimate_trainings(trainings: list[tuple[RunSpec, int]], out: pathlib.Path) -> list[Estimate]:
    """An :class:`Estimate` for each ``(run, env steps left)`` of a plan, from the rates logged
    by the runs under ``out`` (:func:`recent_rate`)."""
    logged, here = {}, {}
    if out.is_dir():
        for d in sorted(out.iterdir()):
            if d.is_dir() and (rate := recent_rate(d)) is not None:
                logged[d.name], here[d.name] = rate, logged_here(d)
    estimates = []
    for spec, steps_left in trainings:
        rate, donors = logged.get(spec.name), [spec.name]
        if rate is None:  # borrow: the same configuration's seeds, else the method's runs, else its twins'
            donors = []
            for same in (configuration_name, _method, _cost_twins):
                key = same(spec.name)
                donors = [n for n in logged if key is not None and same(n) == key]
                if donors:
                    rate = statistics.median(logged[n] for n in donors)
                    break
        source = ", ".join(donors) or None
        where = [here[n] for n in donors if n in here]
        on_this = False if False in where else (None if None in where else True)
        estimates.append(Estimate(spec, max(0, steps_left), rate, source, on_this if rate is not None else None))
    return estimates


def total_line(estimates: list[Estimate], parallel: int | None) -> str:
    """One line: the trainings' hours one after another and, with ``parallel`` training at once
    (None: unknown, e.g. a cluster's), the least it could take."""
    if not estimates:
        return "training: nothing left to train"
    known = [e.hours for e in estimates if e.hours is not None]
    if not known:
        return "training: no rate logged under the output folder yet, so no estimate"
    hours = sum(known)
    missing = len(estimates) - len(known)
    at_once = ""
    if parallel and parallel > 1:  # the longest run alone bounds it too
        at_once = f", at least {max(hours / parallel, max(known)):.1f} h with {parallel} at once"
    left_out = f" ({missing} run{'s' if missing > 1 else ''} with no rate logged left out)" if missing else ""
    elsewhere = sum(1 for e in estimates if e.hours is not None and e.here is not True)
    caveat = (f"; {elsewhere} of the {len(known)} rates come from another machine or one not recorded"
              if elsewhere else "")
    return f"training: about {hours:.1f} h one after another at the rates logged{at_once}{left_out}{caveat}"


def logged_eval_seconds(out: pathlib.Path) -> dict[str, list[float]]:
    """The wall seconds of each evaluation under ``out`` that logged them (``wall_s`` of its
    report, which ``bevnav reproduce`` writes since 2026-12-21), by file name without its
    suffix: ``{"lobby-p20": [...], "square-p0-footprint": [...]}``."""
    logged: dict[str, list[float]] = {}
    for js in sorted(out.glob("*/eval/*.json")) if out.is_dir() else []:
        try:
            seconds = json.loads(js.read_text()).get("wall_s")
        except (OSError, ValueError, AttributeError):  # unreadable, half-written or not a report
            continue
        if isinstance(seconds, (int, float)) and seconds > 0:
            logged.setdefault(js.stem, []).append(float(seconds))
    return logged


def eval_line(stems: list[str], out: pathlib.Path, parallel: int | None) -> str | None:
    """One line on a plan's evaluations left (``stems``: each one's file name without suffix,
    ``lobby-p20``): their hours at the median time logged for the same setting and collision
    model, else over all logged; None with none left. Like the trainings' rates, the times are
    what this folder's evaluations took beside whatever else ran then."""
    if not stems:
        return None
    logged = logged_eval_seconds(out)
    everything = [x for xs in logged.values() for x in xs]
    if not everything:
        return f"evaluations: {len(stems)} to run; none under the output folder logged its time yet, so no estimate"
    seconds = sum(statistics.median(logged.get(stem) or everything) for stem in stems)
    at_once = f", at least {seconds / parallel / 3600:.1f} h with {parallel} at once" if parallel and parallel > 1 else ""
    return (f"evaluations: {len(stems)} to run, about {seconds / 3600:.1f} h one after another at the times "
            f"logged by {len(everything)} ({statistics.median(everything):.0f} s each, median){at_once}")


def plan_line(spent: dict[str, float | None], estimates: list[Estimate], seeds: int) -> str:
    """One line on the whole plan: the hours its runs have logged (``spent``: run name ->
    :func:`logged_hours`, done and part-done runs) plus the hours estimated for what is left,
    and that total per seed (the core-hours one seed of the plan costs at these rates)."""
    logged = sum(h for h in spent.values() if h is not None)
    left = [e.hours for e in estimates]
    if any(h is None for h in left):
        return f"plan: about {logged:.1f} h logged so far; some runs have no rate, so no total"
    total = logged + sum(left)
    done = sum(1 for h in spent.values() if h is not None)
    return (f"plan: about {total:.1f} h of training in all ({logged:.1f} h logged by {done} runs, "
            f"{sum(left):.1f} h left), {total / max(1, seeds):.1f} h a seed")


@dataclass
class PlanEstimate:
    """A plan's trainings left (``(run, "new" | "resume" | "busy")``, busy runs included: another
    process trains them, but they are the plan's work all the same), the step each has logged,
    their :class:`Estimate`, and ``spent``: :func:`logged_hours` of every run the plan has started."""

    left: list[tuple[RunSpec, str]]
    steps: list[int | None]
    estimates: list[Estimate]
    spent: dict[str, float | None]

    def lines(self, seeds: int, parallel: int | None) -> list[str]:
        """:func:`plan_line` and :func:`total_line`."""
        return [plan_line(self.spent, self.estimates, seeds), total_line(self.estimates, parallel)]


def plan_estimate(p, rc) -> PlanEstimate:
    """:class:`PlanEstimate` of a :class:`~bevnav.reproduce.runner.Plan` under ``rc``
    (a :class:`~bevnav.reproduce.config.ReproduceConfig`)."""
    out = pathlib.Path(rc.out)
    left = list(p.train) + [(spec, "busy") for spec, _ in p.busy]
    steps = [logged_step(out / spec.name) if state != "new" else None for spec, state in left]
    estimates = estimate_trainings([(spec, rc.steps - (s or 0)) for (spec, _), s in zip(left, steps)], out)
    started = [*p.done_runs, *(spec for spec, _ in left)]  # new runs log nothing: None
    return PlanEstimate(left, steps, estimates, {spec.name: logged_hours(out / spec.name) for spec in started})
