"""A table's results as Markdown: our mean and 95% interval over seeds beside the paper's numbers,
learning curves and trajectory plots.

With two or more seeds the interval is Student's t over the per-seed values (each seed's value is
the metric over the fixed episode set). With one seed it is the episode-level interval of that
seed's evaluation (Wilson for SR, bootstrap for the rest), marked as such.
"""

from __future__ import annotations

import json
import pathlib
import shutil
from collections import Counter

from bevnav.report import (_eval_episodes, curve_summary, plot_curves, plot_endings, plot_method_curves,
                           plot_results)
from bevnav.reproduce.cache import eval_paths, logged_step, report_commit, report_eval_code
from bevnav.reproduce.cells import (DIGITS, LIST_SEEDS_UP_TO, episode_interval, format_cell, num_or_nan, paper_cell,
                                    row_results, seed_cell)
from bevnav.reproduce.config import ReproduceConfig
from bevnav.reproduce.endings import (ENDING_TITLES, ENDINGS, ending_lines, ending_rows, episode_count,
                                      shown_endings)
from bevnav.reproduce.jobs import floor_eval
from bevnav.reproduce.paired import paired_stats
from bevnav.reproduce.tables import METRICS, Row, RunSpec, Table

COLLISIONS = {"disc": "collisions within the env's 0.3 m disc about base_link",
              "footprint": "collisions of the P3-DX's own 0.44 x 0.38 m footprint (`--collision footprint`)"}
COLLISION_TITLES = {"disc": "0.3 m disc", "footprint": "P3-DX footprint"}  # the same, in a figure's title


def row_reports(row: Row, rc: ReproduceConfig) -> dict[int, dict]:
    """seed -> the evaluation report of that seed's run in the row's setting, for those that exist."""
    reports = {}
    for s in range(rc.seeds):
        path, _ = eval_paths(pathlib.Path(rc.out) / row.run(s).name, row.world, row.pedestrians, rc.collision)
        if path.exists():
            reports[s] = json.loads(path.read_text())
    return reports


def table_reports(table: Table, rc: ReproduceConfig) -> list[dict[int, dict]]:
    """:func:`row_reports` of each of ``table.rows``, in order: every evaluation JSON of the table
    read once."""
    return [row_reports(row, rc) for row in table.rows]


def code_line(evals: list[dict[int, dict]]) -> str:
    """Which evaluation codes wrote a table's evaluations (:func:`~bevnav.reproduce.cache.report_eval_code`),
    most used first, each with the commits that ran it.

    One policy's evaluation moves by a few episodes between versions of the simulator, encoders
    or agent that round floats differently (docs/experiments.md, "How far float rounding moves an
    evaluation"), so a table says whether its numbers share one. Reports written by processes
    that started before reports named their code (2026-12-17) count as "not recorded", those whose
    commit had uncommitted changes or is missing from this checkout as "not known"."""
    commits: dict[str, set[str]] = {}
    counts: Counter = Counter()
    for reports in evals:
        for r in reports.values():
            fp = report_eval_code(r)
            # no fingerprint: none recorded, or the commit it names had uncommitted changes (or is not here)
            key = f"`{fp}`" if fp else "not known" if r.get("code") else "not recorded"
            counts[key] += 1
            if fp and (commit := report_commit(r)):
                commits.setdefault(key, set()).add(commit[:7])
    if not counts:
        return ""
    see = ("(docs/experiments.md, \"How far float rounding moves an evaluation\"). "
           "`--eval-only --same-code` re-runs them with one.")
    if list(counts) == ["not recorded"]:
        return ("No evaluation here recorded its code version (processes started before 2026-12-17 did not); "
                f"float rounding may differ between them {see}")

    def named(key: str, n: int) -> str:
        c = sorted(commits.get(key, ()))
        return f"{key} ({n}" + (f"; commit{'s' * (len(c) > 1)} {', '.join(c)}" if c else "") + ")"

    ranked = counts.most_common()
    what = "evaluation code (the fingerprint of `bevnav.machine.EVAL_CODE`'s files)"
    if len(ranked) == 1:
        return f"Every evaluation ran with one {what}: {named(*ranked[0])}.{redone_note(evals)}"
    parts = ", ".join(named(k, n) for k, n in ranked)
    return (f"The evaluations ran with {len(ranked)} versions of the {what}: {parts}; float rounding may "
            f"differ between them, which moves a few episodes {see}")


def redone_note(evals: list[dict[int, dict]]) -> str:
    """`` N of them redid an evaluation of another code: K of their M episodes end otherwise.``
    from the reports' ``replaced`` record (:func:`~bevnav.reproduce.jobs.replaced_report`),
    so a ``--same-code`` redo says what it moved; ``""`` when none did."""
    redone = [r for reports in evals for r in reports.values()
              if r.get("replaced") and r["replaced"].get("eval_code") != report_eval_code(r)]
    if not redone:
        return ""
    changed = sum(r["replaced"].get("episodes_changed", 0) for r in redone)
    episodes = sum(len(r.get("episodes", ())) for r in redone)
    return (f" {len(redone)} of them redid an evaluation of another code: {changed} of their {episodes} "
            f"episodes {'ends' if changed == 1 else 'end'} otherwise.")


def run_states(table: Table, rc: ReproduceConfig) -> list[str]:
    """One Markdown line per run the table needs: finished, training (to which step) or not started."""
    lines = []
    for spec in sorted(table.runs(rc.seeds), key=RunSpec.method_key):
        run_dir = pathlib.Path(rc.out) / spec.name
        done = run_dir / "done.json"
        if done.exists():
            state = f"finished at {json.loads(done.read_text())['step'] / 1000:.4g}k steps"
        elif (step := logged_step(run_dir)) is not None:
            state = f"trained to {step / 1000:.4g}k of {rc.steps / 1000:.4g}k steps so far"
        else:
            state = "not started"
        lines.append(f"- `{spec.name}`: {state}")
    return lines


def recipe_text(rc: ReproduceConfig) -> str:
    """The training settings that depart from the paper, in words."""
    t = rc.train
    pool = rc.sac.get("pool", "max")
    return (f"reward weights velocity {t.get('velocity_weight', 1.0):g} / progress {t.get('progress_weight', 1.0):g} "
            f"(paper 1 / 1) and BEV pooling {pool}{' (paper)' if pool == 'max' else ' (paper: max)'}")


def paired_lines(table: Table, evals: list[dict[int, dict]]) -> list[str]:
    """Markdown rows comparing, per setting, bevnav (K = 3) with each other row on the same
    episodes, the seeds both have pooled (:mod:`bevnav.reproduce.paired`), then each pair over the
    crowd sizes it met in pooled (Table 2's 5 / 10 / 15 / 20); none when no setting has two rows
    with evaluations. ``evals`` is :func:`table_reports`."""

    def line(world, peds, pair: str, seeds: str, a: list[dict], b: list[dict]) -> str:
        x = paired_stats(a, b)
        lo, hi = x["diff_ci"]
        return (f"| {world} | {peds} | {pair} | {seeds} | {x['episodes']} | {x['a_only']} | {x['b_only']} | "
                f"{x['sr_a']:.2f} | {x['sr_b']:.2f} | {x['sr_a'] - x['sr_b']:+.2f} [{lo:+.2f}, {hi:+.2f}] | "
                f"{x['p']:.3g} |")

    lines = []
    crowds: dict[tuple[str, str], list] = {}  # (world, pair) -> per crowd setting (pedestrians, seeds, A, B)
    settings = list(dict.fromkeys((row.world, row.pedestrians) for row in table.rows))
    for world, peds in settings:
        rows = [(row, ev) for row, ev in zip(table.rows, evals) if (row.world, row.pedestrians) == (world, peds)]
        ref, a_reports = next(((row, ev) for row, ev in rows if row.method == "bevnav" and row.k is None),
                              (None, None))
        if ref is None:
            continue
        for other, b_reports in rows:
            seeds = sorted(set(a_reports) & set(b_reports))
            if other is ref or not seeds:
                continue
            pair = f"{_label(ref, table)} vs {_label(other, table)}"
            a, b = [a_reports[s] for s in seeds], [b_reports[s] for s in seeds]
            lines.append(line(world, peds, pair, ", ".join(map(str, seeds)), a, b))
            if peds:
                crowds.setdefault((world, pair), []).append((peds, seeds, a, b))
    # the crowd sizes pooled (Table 2's four), where a pair met in more than one of them
    for (world, pair), parts in crowds.items():
        if len(parts) > 1:
            seeds = sorted({s for _, ss, _, _ in parts for s in ss})
            lines.append(line(world, "/".join(str(p[0]) for p in parts) + " pooled", pair,
                              ", ".join(map(str, seeds)), [r for p in parts for r in p[2]],
                              [r for p in parts for r in p[3]]))
    if not lines:
        return []
    return ["", "## Paired comparisons", "",
            "Every method meets the same episodes, so per-episode outcomes pair up: seed i of one run is paired with "
            "seed i of the other, the seeds both have are pooled, and only the episodes one policy solves and the "
            "other does not count (exact McNemar test, two-sided); A - B is the difference of the SRs with its 95% "
            "bootstrap interval over the paired episodes; \"pooled\" lines pool the crowd sizes too. "
            "This asks whether these trained policies differ on this episode distribution; the seed-to-seed "
            "spread of a method is in the intervals above, not here.",
            "", "| world | pedestrians | A vs B | seeds | episodes | A only | B only | SR A | SR B | A - B [95%] | p |",
            "|---|---|---|---|---|---|---|---|---|---|---|", *lines]


def _label(row: Row, table: Table) -> str:
    return row.method + (f" K={3 if row.k is None else row.k}" if table.name == "table3" else "")


WORLD_TITLES = {"square": "Square-World", "lobby": "Lobby-World"}  # world -> its name in prose and tables


def beyond_paper_note(table: Table) -> str:
    """The sentence under a report's table naming its rows beyond the paper and their worlds
    (e.g. "drq-b in Square-World and Lobby-World; sac-b in Lobby-World"); "" when it has none."""
    beyond: dict[str, list[str]] = {}  # label -> the worlds of its rows beyond the paper, in row order
    for row in table.rows:
        if row.in_paper:
            continue
        worlds = beyond.setdefault(_label(row, table), [])
        if row.world not in worlds:
            worlds.append(row.world)
    if not beyond:
        return ""
    where = "; ".join(f"{label} in {' and '.join(WORLD_TITLES.get(w, w) for w in worlds)}"
                      for label, worlds in beyond.items())
    return (f"Rows with – in the paper's columns are beyond the paper's table ({where}): evaluated on the same "
            "episodes as every other row (`BEYOND_PAPER` in `bevnav/reproduce/tables.py` says why).")


def _setting_label(world: str, pedestrians: int) -> str:
    return world if pedestrians == 0 else f"{world}\n{pedestrians} peds"


#: the steps, as fractions of the step budget, at which "How fast they learn" reads each curve


CURVE_FRACTIONS = (0.25, 0.5, 0.75, 1.0)


def learning_speed_lines(groups: dict[str, list[pathlib.Path]], rc: ReproduceConfig) -> list[str]:
    """Markdown: each configuration's learning curves in numbers (:func:`bevnav.report.curve_summary`),
    seeds pooled; ``groups``: label -> the run directories of its seeds."""
    at = tuple(int(f * rc.steps) for f in CURVE_FRACTIONS)
    episodes = next((n for runs in groups.values() for r in runs if (n := _eval_episodes(r))), None)
    lines = ["", "### How fast they learn", "",
             f"The periodic evaluations above ({episodes or '`eval_episodes`'} fixed episodes each, the same for "
             "every run, deterministic policy, training reward and collision model) read at a few steps, with "
             f"their mean over the whole run (to {rc.steps / 1000:g}k) and the success rate of every training "
             "episode to then (stochastic policy): areas under the two curves, which say how fast a method "
             "learns and are less noisy than any one evaluation. The last two are for runs that have got to "
             "the end. Mean ± 95% t-interval over seeds, each seed's value in brackets.", "",
             "| method | " + " | ".join(f"eval SR at {s / 1000:g}k" for s in at)
             + " | mean eval SR | training success |",
             "|" + "---|" * (len(at) + 3)]
    for label, runs in groups.items():
        summaries = [curve_summary(r, at, rc.steps) for r in runs]
        cells = [seed_cell([x["sr_at"][s] for x in summaries]) for s in at]
        cells += [seed_cell([x[key] for x in summaries]) for key in ("mean_eval_sr", "train_success")]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def endings_section(table: Table, evals: list[dict[int, dict]], collision: str, fig_dir: pathlib.Path,
                    stem: str) -> list[str]:
    """The report's "How episodes end" (:mod:`bevnav.reproduce.endings`): its table, and
    ``<fig_dir>/endings.png`` with a panel per setting; none when nothing is evaluated."""
    rows = ending_rows([(row.world, row.pedestrians, _label(row, table)) for row in table.rows], evals)
    if not rows:
        return []
    panels: dict[str, list] = {}
    for (world, peds, method), _, counts in rows:
        setting = WORLD_TITLES.get(world, world) + (f", {peds} pedestrians" if peds else "")
        n = episode_count(counts)
        panels.setdefault(setting, []).append((method, {e: counts[e] / n for e in ENDINGS}))
    fig = plot_endings(panels, shown_endings(rows), ENDING_TITLES, fig_dir / "endings.png",
                       title=f"{table.name}: how episodes end ({COLLISION_TITLES[collision]})")
    return ending_lines(rows, f"{stem}/{fig.name}")


def write_table(table: Table, rc: ReproduceConfig, results_dir: str | pathlib.Path, command: str) -> pathlib.Path:
    """Write ``<results_dir>/<table>.md`` (+ curves PNG and a folder of trajectory plots);
    ``<table>-footprint.md`` for evaluations with the footprint collision model."""
    results_dir = pathlib.Path(results_dir)
    stem = table.name + ("" if rc.collision == "disc" else f"-{rc.collision}")
    fig_dir = results_dir / stem
    fig_dir.mkdir(parents=True, exist_ok=True)
    evals = table_reports(table, rc)
    rows = [(row, row_results(ev)) for row, ev in zip(table.rows, evals)]
    lines = _header_lines(table, rc, rows, evals, command)
    lines += _row_lines(table, rows)
    floor_lines, floors = _floor_lines(table, rc)
    lines += floor_lines
    note = beyond_paper_note(table)
    if note:
        lines += ["", note]
    groups: dict[str, list[dict]] = {}
    for row, res in rows:
        groups.setdefault(_setting_label(row.world, row.pedestrians), []).append(
            {"method": _label(row, table), "values": {m: res[f"{m}_per_seed"] for m in METRICS}, "paper": row.paper})
    glance = plot_results(groups, floors, fig_dir / "results.png", title=f"{table.name}: ours beside the paper")
    lines += ["", f"![{table.name} at a glance]({stem}/{glance.name})"]
    lines += paired_lines(table, evals)
    lines += endings_section(table, evals, rc.collision, fig_dir, stem)
    lines += ["", "## Runs", "", f"What the table's {rc.seeds} seeds need, and how far each is:", "",
              *run_states(table, rc)]
    lines += _curve_lines(table, rc, fig_dir, stem)
    lines += _trajectory_lines(rows, rc, fig_dir, stem)
    path = results_dir / f"{stem}.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _header_lines(table: Table, rc: ReproduceConfig, rows: list, evals: list, command: str) -> list[str]:
    """The title, what was run and how it is scored, the command, the evaluation codes."""
    seeds_seen = max((r["seeds"] for _, r in rows), default=0)
    ci_note = (f"mean ± 95% t-interval over seeds (each seed's value in brackets, in seed order, up to "
               f"{LIST_SEEDS_UP_TO} seeds)" if seeds_seen > 1
               else "one seed: [lo, hi] is the 95% interval over its episodes (Wilson for SR, bootstrap otherwise)")
    lines = [f"# {table.title}", "",
             f"Ours: bevnav's embedded simulator (not Gazebo), `{rc.preset}` preset, trained in Square-World "
             f"(steps: the evaluated policies' env steps), seeds per row as listed (of {rc.seeds} asked), "
             f"{rc.episodes} evaluation "
             f"episodes per setting (episode set seed {rc.episode_seed}), scored with the paper's eq. 1 reward "
             f"and {COLLISIONS[rc.collision]}; "
             f"trained with {recipe_text(rc)}; "
             f"{ci_note}. Paper: Gazebo, 100 episodes, one number per cell. Velocity is m/s over successful "
             "episodes.", "",
             f"Produced by `{command}`.", ""]
    codes = code_line(evals)
    return lines + ([codes, ""] if codes else [])


def _row_lines(table: Table, rows: list) -> list[str]:
    """The table's header and one line per row: ours (mean, interval, per seed) beside the paper."""
    extra = "| K " if table.name == "table3" else ""
    lines = [f"| world | pedestrians | method {extra}| seeds | steps | SR ours | SR paper | velocity ours "
             "| velocity paper | SPL ours | SPL paper | reward ours | reward paper |",
             "|" + "---|" * (13 + bool(extra))]
    for row, res in rows:
        k = f"| {3 if row.k is None else row.k} " if extra else ""
        cells = []
        for m in METRICS:
            cells += [format_cell(*res[m], DIGITS[m], res[f"{m}_per_seed"]), paper_cell(row, m)]
        steps = "/".join(f"{n / 1000:.4g}k" if n >= 1000 else str(n) for n in res["steps"]) or "–"
        lines.append(f"| {row.world} | {row.pedestrians} | {row.method} {k}| {res['seeds']} | {steps} | "
                     + " | ".join(cells) + " |")
    return lines


def _floor_lines(table: Table, rc: ReproduceConfig) -> tuple[list[str], dict]:
    """The floor: the scripted goal-seeker (ignores obstacles) on the same episode sets; the
    lines and its metrics per setting."""
    extra = table.name == "table3"
    lines, floors = [], {}
    for world, peds in sorted({(row.world, row.pedestrians) for row in table.rows}):
        m = floors[_setting_label(world, peds)] = floor_eval(world, peds, rc)["metrics"]
        cells = []
        for name in METRICS:
            cells += [format_cell(num_or_nan(m.get(name)), episode_interval(m, name), DIGITS[name]), "–"]
        k = "| – " if extra else ""
        lines.append(f"| {world} | {peds} | goal-seeker (scripted floor) {k}| – | – | " + " | ".join(cells) + " |")
    lines += ["", "goal-seeker: turns to the goal and drives, ignoring the cloud "
              "(`bevnav eval --scripted`); its SR is what reaching goals with nothing in the way gives."]
    return lines, floors


def _curve_lines(table: Table, rc: ReproduceConfig, fig_dir: pathlib.Path, stem: str) -> list[str]:
    """The learning curves of every run the table uses (per method, and every run with its
    losses) and the learning-speed lines."""
    specs = sorted(table.runs(rc.seeds), key=RunSpec.method_key)
    run_dirs = [pathlib.Path(rc.out) / spec.name for spec in specs]
    run_dirs = [d for d in run_dirs if (d / "eval.csv").exists() or (d / "train.csv").exists()]
    if not run_dirs:
        return []
    groups: dict[str, list[pathlib.Path]] = {}
    for spec in specs:
        d = pathlib.Path(rc.out) / spec.name
        if d in run_dirs:
            groups.setdefault(spec.method + ("" if spec.k is None else f" K={spec.k}"), []).append(d)
    per_method = plot_method_curves(groups, fig_dir / "curves_by_method.png",
                                    title=f"{table.name}: training, per method")
    curves = plot_curves(run_dirs, fig_dir / "curves.png", title=f"{table.name}: training runs")
    lines = ["", "## Learning curves", "",
             "The trainer's periodic evaluations (`eval_episodes` fixed episodes, training reward) and the "
             "training episodes' success, mean over seeds with the min-max band:", "",
             f"![learning curves per method]({stem}/{per_method.name})", "",
             "Every run, with its losses:", "", f"![learning curves]({stem}/{pathlib.Path(curves).name})"]
    return lines + learning_speed_lines(groups, rc)


def _trajectory_lines(rows: list, rc: ReproduceConfig, fig_dir: pathlib.Path, stem: str) -> list[str]:
    """Seed 0's trajectory plot per row, copied beside the report; a plot already there is kept
    when the run has none (the repo's artifacts/ holds the runs without their plots, which live
    in docs/results/ once)."""
    shots = []
    for row, _ in rows:
        _, png = eval_paths(pathlib.Path(rc.out) / row.run(0).name, row.world, row.pedestrians, rc.collision)
        dst = fig_dir / f"{row.run(0).name}_{row.setting}.png"
        if png.exists():
            shutil.copy2(png, dst)
        if dst.exists():
            shots.append(f"![{row.run(0).name} in {row.setting}]({stem}/{dst.name})")
    return ["", "## Trajectories (seed 0)", "", *shots] if shots else []
