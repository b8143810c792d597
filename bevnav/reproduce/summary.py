"""``docs/results/summary.md``: the success rates of every table in one Markdown table, with
both collision models side by side, for the README.

The README's results table is this file's table, copied by ``tools/readme_results.py`` (a
test checks that the two agree), so that the README's numbers always come from the command
that wrote the reports. The per-table reports (:func:`bevnav.reproduce.report.write_table`)
hold the rest: velocity, SPL, reward, curves, paired tests.
"""

from __future__ import annotations

import dataclasses
import pathlib

from bevnav.reproduce.report import (COLLISIONS, WORLD_TITLES, format_cell, paper_cell, recipe_text, row_reports,
                                     row_results)
from bevnav.reproduce.runner import ReproduceConfig, floor_eval
from bevnav.reproduce.tables import DEFAULT_K, Row, Table

FLOOR = "goal-seeker (floor)"


def _configuration(row: Row) -> str:
    if row.k is None:
        return row.method
    return f"{row.method} K = {row.k}" + (" (no TCL)" if row.k == 0 else "")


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
    path.write_text("\n".join(header + summary_lines(tables, rc) + ["<!-- end of results table -->"]) + "\n")
    return path
