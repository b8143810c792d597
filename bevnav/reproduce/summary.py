"""``docs/results/summary.md``: the success rates of every table in one Markdown table, with
both collision models side by side, for the README.

Below it, every configuration's success rates aggregated over a group of settings and its seeds
(:mod:`bevnav.analysis.aggregate`: interquartile mean and the probability that bevnav beats it,
with stratified bootstrap intervals over the seeds), and ``aggregate.png``, their picture; then
every configuration paired with bevnav on the same episodes (exact McNemar), line by line; and
what the runs cost (hours, rates, CPUs) with the plan's totals. ``summary.json`` holds the
same as data (:func:`summary_data`).

The README's results tables are this file's, copied by ``tools/readme_results.py`` (a
test checks that they agree), so that the README's numbers always come from the command
that wrote the reports. The per-table reports (:func:`bevnav.reproduce.report.write_table`)
hold the rest: velocity, SPL, reward, curves, paired tests.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import re

from bevnav.analysis.aggregate import REPS, MethodAggregate, aggregate, format_estimate
from bevnav.report import plot_aggregates, plot_paired
from bevnav.reproduce.cells import format_cell, paper_cell, row_results
from bevnav.reproduce.report import COLLISION_TITLES, COLLISIONS, WORLD_TITLES, recipe_text, row_reports
from bevnav.reproduce.config import ReproduceConfig
from bevnav.reproduce.jobs import floor_eval
from bevnav.reproduce.tables import DEFAULT_K, METRICS, Row, Table

FLOOR = "goal-seeker (floor)"
REFERENCE = "bevnav"  # the configuration every other one is compared with in the aggregates


def _configuration(row: Row, k_default: bool = False) -> str:
    """``bevnav``, ``bevnav K = 1``; with ``k_default`` a row of the default K says ``K = 3``."""
    k = DEFAULT_K if row.k is None and k_default else row.k
    if k is None:
        return row.method
    return f"{row.method} K = {k}" + (" (no TCL)" if k == 0 else "")


def _groups(table: Table) -> dict[tuple, list[Row]]:
    """A table's rows by (world, configuration), in the table's order; a group's rows differ
    only in the pedestrians (Table 2's 5 / 10 / 15 / 20 share a line). Table 3's K = 3 row is
    left out: its runs and episodes are Table 1's Square-World ``bevnav`` row."""
    groups: dict[tuple, list[Row]] = {}
    for row in table.rows:
        if table.name == "table3" and row.k in (None, DEFAULT_K):
            continue
        groups.setdefault((row.world, _configuration(row)), []).append(row)
    return groups


def _setting(table: Table, world: str, rows: list[Row]) -> str:
    peds = [r.pedestrians for r in rows]
    s = WORLD_TITLES.get(world, world)
    if any(peds):
        s += " + " + " / ".join(map(str, peds)) + " pedestrians"
    return s + (f", {table.name.replace('table', 'Table ')}" if table.name == "table3" else "")


def _sr_cell(results: list[dict]) -> str:
    """One setting: mean with its interval (and each seed's value); several: the means, joined."""
    if len(results) == 1:
        r = results[0]
        return format_cell(*r["sr"], 2, r["sr_per_seed"])
    return " / ".join(format_cell(r["sr"][0], float("nan"), 2) for r in results)


def _seeds_cell(results: list[dict]) -> str:
    counts = [r["seeds"] for r in results]
    return str(counts[0]) if len(set(counts)) == 1 else " / ".join(map(str, counts))


def summary_lines(tables: list[Table], rc: ReproduceConfig) -> list[str]:
    """The Markdown table: one line per (setting, configuration) with an evaluation in either
    collision model, then the scripted floor of each world without pedestrians."""
    models = {c: dataclasses.replace(rc, collision=c) for c in COLLISIONS}
    lines = ["| setting | method | seeds | SR, 0.3 m disc | SR, P3-DX footprint | paper |",
             "| --- | --- | ---: | --- | --- | ---: |"]
    for table in tables:
        for (world, config), rows in _groups(table).items():
            results = {c: [row_results(row_reports(row, m)) for row in rows] for c, m in models.items()}
            if not any(r["seeds"] for rs in results.values() for r in rs):
                continue  # nothing evaluated yet: the table's own report lists it as not started
            seeds = _seeds_cell(results["disc"] if any(r["seeds"] for r in results["disc"]) else results["footprint"])
            paper = " / ".join(paper_cell(row, "sr") for row in rows) if any(r.in_paper for r in rows) else "–"
            lines.append(f"| {_setting(table, world, rows)} | {config} | {seeds} | {_sr_cell(results['disc'])} | "
                         f"{_sr_cell(results['footprint'])} | {paper} |")
    worlds = list(dict.fromkeys(row.world for t in tables for row in t.rows))
    floors = {c: [floor_eval(w, 0, m)["metrics"]["sr"] for w in worlds] for c, m in models.items()}
    cells = {c: " / ".join(format_cell(v, float("nan"), 2) for v in vals) for c, vals in floors.items()}
    lines.append(f"| {' / '.join(WORLD_TITLES.get(w, w) for w in worlds)} | {FLOOR} | – | {cells['disc']} | "
                 f"{cells['footprint']} | – |")
    return lines


def _reference_row(table: Table, row: Row) -> Row | None:
    """The table's bevnav (default K) row in ``row``'s setting, the one every other row is paired with."""
    return next((r for r in table.rows if r.method == REFERENCE and r.k in (None, DEFAULT_K)
                 and (r.world, r.pedestrians) == (row.world, row.pedestrians)), None)


def _paired_cell(x: dict | None) -> str:
    if x is None:
        return "–"
    return f"{x['sr_a']:.2f} / {x['sr_b']:.2f} ({x['a_only']} : {x['b_only']}, p = {x['p']:.2g})"


def paired_summary(tables: list[Table], rc: ReproduceConfig) -> list[dict]:
    """Each configuration against bevnav on the same episodes, per line of :func:`summary_lines`
    (a line of several crowd sizes pools them), the seeds both have pooled; both collision
    models. One dict per line: ``setting``, ``config``, ``seeds`` (per model, e.g. ``"0, 1"``) and
    ``stats`` (per model: :func:`bevnav.reproduce.paired.paired_stats`, None without a pair)."""
    from bevnav.reproduce.paired import paired_stats

    models = {c: dataclasses.replace(rc, collision=c) for c in COLLISIONS}
    out = []
    for table in tables:
        for (world, config), rows in _groups(table).items():
            if config == REFERENCE:
                continue
            stats, seeds = {}, {}
            for c, m in models.items():
                a, b, shared = [], [], set()
                for row in rows:
                    ref = _reference_row(table, row)
                    ra, rb = (row_reports(ref, m), row_reports(row, m)) if ref else ({}, {})
                    both = sorted(set(ra) & set(rb))
                    a += [ra[s] for s in both]
                    b += [rb[s] for s in both]
                    shared |= set(both)
                stats[c] = paired_stats(a, b) if a else None
                seeds[c] = ", ".join(map(str, sorted(shared)))
            if any(stats.values()):
                out.append({"setting": _setting(table, world, rows), "config": config, "seeds": seeds, "stats": stats})
    return out


def paired_summary_lines(tables: list[Table], rc: ReproduceConfig, pairs: list[dict] | None = None) -> list[str]:
    """:func:`paired_summary` (``pairs``, computed when not given) as a Markdown table. A cell: both
    SRs over the paired episodes, the episodes only bevnav / only the other solves, and the exact
    McNemar p."""
    pairs = paired_summary(tables, rc) if pairs is None else pairs
    lines = ["| setting | bevnav vs | seeds | SR bevnav / it (bevnav only : it only, p), 0.3 m disc | "
             "the same, P3-DX footprint |",
             "| --- | --- | ---: | --- | --- |"]
    for x in pairs:
        seed_cell = " / ".join(dict.fromkeys(v for v in x["seeds"].values() if v))
        lines.append(f"| {x['setting']} | {x['config']} | {seed_cell} | {_paired_cell(x['stats']['disc'])} | "
                     f"{_paired_cell(x['stats']['footprint'])} |")
    return lines


def compute_lines(tables: list[Table], rc: ReproduceConfig, parallel: int | None = None) -> list[str]:
    """What the runs cost: per configuration (in sorted run order) each seed's env steps so far,
    hours logged (:func:`~bevnav.reproduce.estimate.logged_hours`), median env steps/s and the
    CPUs it ran on, as a Markdown table; then the dry run's plan and total lines
    (``parallel`` trainings at once, default this machine's cores)."""
    import os

    from bevnav.reproduce.estimate import configuration_name, logged_hours, median_rate, plan_estimate, run_machines
    from bevnav.reproduce.cache import logged_step
    from bevnav.reproduce.runner import plan
    from bevnav.reproduce.tables import merge_tables

    p = plan(merge_tables(tables), rc)
    done = set(p.done_runs)
    configs: dict[str, list] = {}
    for spec in sorted(dict.fromkeys(s for t in tables for s in t.runs(rc.seeds)), key=lambda s: s.method_key()):
        configs.setdefault(configuration_name(spec.name), []).append(spec)
    lines = ["| configuration | seeds done | env steps | hours logged | median env steps/s | CPUs |",
             "| --- | ---: | --- | --- | --- | --- |"]
    for config, specs in configs.items():
        dirs = [pathlib.Path(rc.out) / spec.name for spec in specs]
        steps = [logged_step(d) for d in dirs]
        if not any(steps):
            continue
        hours, rates = [logged_hours(d) for d in dirs], [median_rate(d) for d in dirs]
        cell = lambda xs, f: " / ".join("–" if x is None else f(x) for x in xs)
        cpus = ", ".join(dict.fromkeys(c for d in dirs for c in run_machines(d))) or "not recorded"
        lines.append(f"| {config} | {sum(spec in done for spec in specs)} of {len(specs)} | "
                     f"{cell(steps, lambda x: f'{x / 1000:.0f}k')} | {cell(hours, lambda x: f'{x:.1f}')} | "
                     f"{cell(rates, lambda x: f'{x:.1f}')} | {cpus} |")
    pe = plan_estimate(p, rc)
    return lines + [""] + [f"`{line}`" for line in pe.lines(rc.seeds, parallel or os.cpu_count())]


def aggregate_groups(tables: list[Table]) -> dict[str, list[Row]]:
    """The settings the aggregates pool: Tables 1 and 2 together (their methods in both worlds
    and the crowds), any other table alone (Table 3: its K configurations); title -> rows."""
    groups: dict[str, list[Row]] = {}
    for table in tables:
        title = "Tables 1-2" if table.name in ("table1", "table2") else table.name.replace("table", "Table ")
        groups.setdefault(title, []).extend(table.rows)
    return groups


def _k_group(rows: list[Row]) -> bool:
    """Whether a group compares K (Table 3): its rows of the default K then say ``K = 3``."""
    return any(row.k is not None for row in rows)


def group_scores(rows: list[Row], rc: ReproduceConfig, k_default: bool) -> tuple[list[str], dict[str, list]]:
    """A group's settings (``world-pN``, in row order) and each configuration's SR per run in
    each of them; only configurations evaluated (one seed at least) in every setting."""
    settings = list(dict.fromkeys(row.setting for row in rows))
    by_config: dict[str, dict[str, list[float]]] = {}
    for row in rows:
        reports = row_reports(row, rc)
        by_config.setdefault(_configuration(row, k_default), {})[row.setting] = [
            float(r["metrics"]["sr"]) for r in reports.values()]
    scores = {c: [per[s] for s in settings] for c, per in by_config.items()
              if all(per.get(s) for s in settings)}
    return settings, scores


def _reference(k_default: bool) -> str:
    return f"{REFERENCE} K = {DEFAULT_K}" if k_default else REFERENCE


def _runs_cell(a: MethodAggregate) -> str:
    seeds = set(a.seeds)
    if len(seeds) == 1:
        return f"{a.seeds[0]} x {len(a.seeds)}"
    return f"{min(seeds)}-{max(seeds)} x {len(a.seeds)}"


def aggregates(tables: list[Table], rc: ReproduceConfig) -> dict[tuple[str, str], tuple[list[str], list]]:
    """(group title, collision model) -> (settings, :class:`MethodAggregate` list, reference first)."""
    out = {}
    for title, rows in aggregate_groups(tables).items():
        k_default = _k_group(rows)
        for c in COLLISIONS:
            settings, scores = group_scores(rows, dataclasses.replace(rc, collision=c), k_default)
            ref = _reference(k_default)
            aggs = aggregate(scores, ref)
            out[(title, c)] = (settings, sorted(aggs, key=lambda a: a.label != ref))
    return out


def aggregate_lines(tables: list[Table], rc: ReproduceConfig, aggs=None) -> list[str]:
    """The Markdown table of the aggregates: per group and configuration the interquartile mean
    of its runs' SR over the group's settings and P(bevnav > it), both collision models."""
    aggs = aggregates(tables, rc) if aggs is None else aggs
    lines = ["| settings | method | runs (seeds x settings) | IQM SR, 0.3 m disc | IQM SR, P3-DX footprint | "
             "P(bevnav > it), disc | P(bevnav > it), footprint |",
             "| --- | --- | ---: | --- | --- | --- | --- |"]
    for title in aggregate_groups(tables):
        (settings, disc), (_, foot) = aggs[(title, "disc")], aggs[(title, "footprint")]
        by_model = {"disc": {a.label: a for a in disc}, "footprint": {a.label: a for a in foot}}
        for label in dict.fromkeys([a.label for a in disc] + [a.label for a in foot]):
            d, f = by_model["disc"].get(label), by_model["footprint"].get(label)
            runs = " / ".join(dict.fromkeys(_runs_cell(x) for x in (d, f) if x is not None))
            cells = [format_estimate(getattr(x, attr) if x else None)
                     for attr in ("iqm", "improvement") for x in (d, f)]
            lines.append(f"| {title} ({len(settings)} settings) | {label} | {runs} | " + " | ".join(cells) + " |")
    return lines


def _interval(mean: float, half) -> tuple[float, float]:
    """(low, high) of :func:`~bevnav.reproduce.report.row_results`' interval: a t half-width over
    seeds, or already (low, high) for one seed's episode interval."""
    return tuple(half) if isinstance(half, (tuple, list)) else (mean - half, mean + half)


def summary_data(tables: list[Table], rc: ReproduceConfig, aggs=None, pairs=None) -> dict:
    """What ``summary.md`` shows, as data (``summary.json``): every table row evaluated in either
    collision model with each metric's mean, 95% interval (low, high: Student's t over seeds, or
    with one seed its episode interval) and per-seed values beside the paper's numbers; the aggregates
    (:func:`aggregates`); the paired comparisons (:func:`paired_summary`). NaN is null."""
    from bevnav.evaluate import json_safe

    aggs = aggregates(tables, rc) if aggs is None else aggs
    pairs = paired_summary(tables, rc) if pairs is None else pairs
    rows = []
    for table in tables:
        for row in table.rows:
            for c in COLLISIONS:
                reports = row_reports(row, dataclasses.replace(rc, collision=c))
                if not reports:
                    continue
                res = row_results(reports)
                rows.append({"table": table.name, "method": row.method, "k": row.k, "world": row.world,
                             "pedestrians": row.pedestrians, "collision": c, "seeds": sorted(reports),
                             "steps": res["steps"], "paper": row.paper or None,
                             **{m: {"mean": res[m][0], "interval": _interval(*res[m]), "per_seed": res[f"{m}_per_seed"]}
                                for m in METRICS}})
    return json_safe({
        "preset": rc.preset, "steps": rc.steps, "episodes": rc.episodes, "episode_seed": rc.episode_seed,
        "rows": rows,
        "aggregates": [{"group": title, "collision": c, "settings": settings, **dataclasses.asdict(a)}
                       for (title, c), (settings, found) in aggs.items() for a in found],
        "paired": pairs})


def write_summary(tables: list[Table], rc: ReproduceConfig, results_dir: str | pathlib.Path,
                  command: str) -> pathlib.Path:
    """Write ``<results_dir>/summary.md`` (:func:`summary_lines` with a header on how it was made)."""
    path = pathlib.Path(results_dir) / "summary.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    header = [
        "# Success rates of the paper's tables, as measured here", "",
        f"Embedded simulator, not Gazebo; `{rc.preset}` preset; trained {rc.steps / 1000:g}k env steps in "
        f"Square-World with {recipe_text(rc)}; {rc.episodes} fixed evaluation episodes per setting (episode set "
        f"seed {rc.episode_seed}). A cell is the mean over the seeds evaluated so far, ± the 95% t-interval "
        "with each seed's value in brackets, or with one seed the 95% Wilson interval over its episodes in "
        "square brackets; a line of several settings gives their means. Paper: Gazebo, one number per "
        "cell; – where the paper's tables lack the line (ours, beyond them: `BEYOND_PAPER`). The other "
        "metrics, curves and paired tests are in each table's report.", "",
        f"Produced by `{command}` (both collision models' evaluations, whichever `--collision` it ran with).",
        "", "<!-- results table -->"]
    aggs = aggregates(tables, rc)
    figure = plot_aggregates({f"{title}, {COLLISION_TITLES[c]}": a for (title, c), (_, a) in aggs.items()},
                             path.parent / "aggregate.png")
    middle = [
        "<!-- end of results table -->", "",
        "## Across settings and seeds", "",
        "Each configuration's runs pooled over a group's settings: one SR per (seed, setting). IQM: the "
        "interquartile mean of those SRs; P(bevnav > it): the chance that a bevnav run beats one of its runs in a "
        "setting (ties half), averaged over the settings. Intervals: 95% stratified bootstrap, each setting's "
        f"runs redrawn with replacement ({REPS} times; `bevnav/analysis/aggregate.py`), so they count how the "
        "seeds differ, which the paired tests of the reports do not; with 1-3 seeds they are coarse. "
        "A value without an interval has one seed in some setting: nothing to redraw there. "
        "A configuration is listed once it has a run evaluated in every setting of its group: "
        + "; ".join(f"{t}: {', '.join(aggs[(t, 'disc')][0])}" for t in aggregate_groups(tables)) + ".", "",
        f"![IQM success rate over settings and seeds]({figure.name})", "",
        "<!-- aggregate table -->"]
    paired = [
        "<!-- end of aggregate table -->", "",
        "## Paired on the same episodes", "",
        "Every method meets the same episodes, so each configuration's outcomes pair up with bevnav's (K = 3): "
        "seed i with seed i, the seeds both have pooled, and for a line of several crowd sizes the sizes "
        "pooled too. Only the episodes one policy solves and the other does not count (exact McNemar test, "
        "two-sided). This asks whether these trained policies differ on these episodes; how much a method "
        "moves from seed to seed is what the intervals above count. Each table's report has the same per "
        "setting.", "",
        "<!-- paired table -->"]
    compute = [
        "<!-- end of paired table -->", "",
        "## Compute", "",
        "What each run has cost so far, from its own logs: env steps (`losses.csv`'s last row), hours "
        "(each logged row's env steps over the rate it logged, summed: wall time up to the last row, less "
        "what interruptions lost), the median env steps/s after warm-up, and the CPUs it started or resumed "
        "on (`machines.csv`). Rates depend on what else ran beside them (two trainings share two cores "
        "here). Then the plan's totals, as `bevnav reproduce all --dry-run` prints them.", "",
        "<!-- compute table -->"]
    pairs = paired_summary(tables, rc)
    short = lambda setting: re.sub(r" \+ ([\d /]+) pedestrians", lambda m: f" + {m[1].replace(' / ', ', ')} ped.", setting)
    paired_figure = plot_paired({COLLISION_TITLES[c]: [(f"{short(x['setting'])}: {x['config']}", x["stats"][c])
                                                       for x in pairs if x["stats"][c]] for c in COLLISIONS},
                                path.parent / "paired.png")
    paired[-1:-1] = [f"![SR difference to bevnav on the same episodes]({paired_figure.name})", ""]
    path.write_text("\n".join(header + summary_lines(tables, rc) + middle + aggregate_lines(tables, rc, aggs)
                              + paired + paired_summary_lines(tables, rc, pairs) + compute + compute_lines(tables, rc)
                              + ["<!-- end of compute table -->"]) + "\n")
    data = summary_data(tables, rc, aggs, pairs)
    (path.parent / "summary.json").write_text(json.dumps({"command": command, **data}, indent=1) + "\n")
    return path
