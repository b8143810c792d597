"""Paired comparisons of two policies on the same fixed episodes (exact McNemar).

Every method meets the same episodes (one episode-set seed, episode count and env count), so the
per-episode outcomes pair up. Only the episodes one policy solves and the other does not carry
information, and under "no difference" each of those is a fair coin: the exact binomial test
of the discordant pairs at 1/2 is the exact McNemar test. Pooling several seeds' (or settings')
pairs asks whether these trained policies differ on this episode distribution; how much a
method's result moves from seed to seed is what the t-interval over seeds measures, not this.
"""

from __future__ import annotations

import json
import pathlib
import re

from bevnav.analysis.stats import mcnemar_exact


class UnpairedReports(ValueError):
    """The two evaluations were not played on the same episodes."""


def paired_counts(a_reports: list[dict], b_reports: list[dict]) -> dict:
    """Counts over paired episodes of ``bevnav eval`` reports taken in pairs: both succeed,
    only a, only b, neither. :class:`UnpairedReports` when a pair was not played on the same
    episodes (or the lists differ in length)."""
    if len(a_reports) != len(b_reports):
        raise UnpairedReports(f"{len(a_reports)} reports for A but {len(b_reports)} for B")
    counts = {"both": 0, "a_only": 0, "b_only": 0, "neither": 0}
    for ra, rb in zip(a_reports, b_reports):
        ea, eb = ra["episodes"], rb["episodes"]
        if [e["goal"] for e in ea] != [e["goal"] for e in eb]:
            raise UnpairedReports(f"{ra.get('checkpoint')} and {rb.get('checkpoint')} were not played on the same "
                                  "episodes (seed, episode count and env count must match)")
        for x, y in zip(ea, eb):
            key = ("both" if y["success"] else "a_only") if x["success"] else ("b_only" if y["success"] else "neither")
            counts[key] += 1
    return counts


def difference_interval(counts: dict, level: float = 0.95, reps: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """Bootstrap interval of SR A - SR B over paired episodes: the episodes redrawn with
    replacement, i.e. the four :func:`paired_counts` cells drawn from a multinomial at their
    shares (fixed ``seed``, so a report is reproducible)."""
    import numpy as np

    cells = np.array([counts["both"], counts["a_only"], counts["b_only"], counts["neither"]], np.float64)
    n = int(cells.sum())
    draws = np.random.default_rng(seed).multinomial(n, cells / n, size=reps)
    diff = (draws[:, 1] - draws[:, 2]) / n
    lo, hi = np.quantile(diff, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def paired_stats(a_reports: list[dict], b_reports: list[dict]) -> dict:
    """:func:`paired_counts` plus ``episodes``, both success rates (``sr_a``, ``sr_b``) over the
    paired episodes, the exact McNemar ``p`` and ``diff_ci``, the 95% bootstrap interval of
    ``sr_a - sr_b`` (:func:`difference_interval`)."""
    c = paired_counts(a_reports, b_reports)
    n = sum(c.values())
    return {**c, "episodes": n, "sr_a": (c["both"] + c["a_only"]) / n, "sr_b": (c["both"] + c["b_only"]) / n,
            "p": mcnemar_exact(c["a_only"], c["b_only"]), "diff_ci": difference_interval(c)}


def outcomes(reports: list[dict]) -> dict[str, float]:
    """How a policy fails and how it succeeds, over all the reports' episodes: the collision,
    pedestrian-collision and timeout rates, the mean time to goal of the successes (s) and the
    mean closest approach to a pedestrian (m, episodes with pedestrians; nan without)."""
    eps = [e for r in reports for e in r["episodes"]]
    n = len(eps)
    times = [e["time"] for e in eps if e["success"]]
    closest = [e["min_pedestrian_distance"] for e in eps if e.get("min_pedestrian_distance") is not None]
    mean = lambda xs: sum(xs) / len(xs) if xs else float("nan")
    return {
        "collision": sum(bool(e["collision"]) for e in eps) / n,
        # from the metrics: older reports' episodes do not say what was hit (None: no pedestrians)
        "pedestrian collision": sum((r["metrics"].get("pedestrian_collision_rate") or 0.0) * len(r["episodes"])
                                    for r in reports) / n,
        "timeout": sum(bool(e["timeout"]) for e in eps) / n,
        "time to goal": mean(times),
        "closest pedestrian": mean(closest),
    }


# ------------------------------------------------------------------------------------------
# Two groups of runs, setting by setting (``bevnav compare``)
# ------------------------------------------------------------------------------------------
EVAL_NAME = re.compile(r"^(?P<world>.+)-p(?P<pedestrians>\d+)(?:-(?P<collision>footprint))?\.json$")
WORLD_ORDER = ("square", "lobby")  # settings in the tables' order, other worlds after
CROWDS = "lobby-p5..20"  # the pooled line of Table 2's crowds


def run_evaluations(run: pathlib.Path, collision: str) -> dict[str, pathlib.Path]:
    """``setting -> eval JSON`` of a run directory (``eval/<world>-p<N>[-footprint].json``) under one
    collision model."""
    found = {}
    for path in sorted((pathlib.Path(run) / "eval").glob("*.json")):
        m = EVAL_NAME.match(path.name)
        if m and (m["collision"] or "disc") == collision:
            found[f"{m['world']}-p{m['pedestrians']}"] = path
    return found


def _setting_key(setting: str) -> tuple:
    world, peds = setting.rsplit("-p", 1)
    return (WORLD_ORDER.index(world) if world in WORLD_ORDER else len(WORLD_ORDER), world, int(peds))


def compare_runs(a_runs: list[pathlib.Path], b_runs: list[pathlib.Path], collision: str = "disc") -> list[dict]:
    """Paired comparison of two groups of runs (seed i of A with seed i of B) in every setting
    all of them were evaluated in, then Table 2's crowds pooled (when all four are there) and
    every setting pooled. One dict per line: setting, episodes, the paired counts, both SRs, the
    exact McNemar p and :func:`outcomes` of each side. :class:`UnpairedReports` when a pair was
    not played on the same episodes or the groups differ in size."""
    if len(a_runs) != len(b_runs):
        raise UnpairedReports(f"{len(a_runs)} runs for A but {len(b_runs)} for B (seed i of one is paired with "
                              "seed i of the other)")
    found = [run_evaluations(r, collision) for r in [*a_runs, *b_runs]]
    settings = sorted(set.intersection(*(set(f) for f in found)), key=_setting_key) if found else []
    load = lambda group, s: [json.loads(f[s].read_text()) for f in group]
    reports = {s: (load(found[:len(a_runs)], s), load(found[len(a_runs):], s)) for s in settings}
    groups = [(s, [s]) for s in settings]
    crowd = [f"lobby-p{n}" for n in (5, 10, 15, 20)]
    if all(s in reports for s in crowd):
        groups.append((CROWDS, crowd))
    if len(settings) > 1:
        groups.append(("all", settings))
    lines = []
    for name, members in groups:
        a = [r for s in members for r in reports[s][0]]
        b = [r for s in members for r in reports[s][1]]
        lines.append({"setting": name, "collision": collision, **paired_stats(a, b),
                      "a": outcomes(a), "b": outcomes(b)})
    return lines


def episode_report(report: dict) -> dict:
    """``report`` with its outcomes as ``episodes``: a world-set report (``bevnav eval
    --benchmark``, one episode per world in ``per_world``) becomes one episode per world, its
    world standing for the goal that pairs episodes; an episode report is returned as it is."""
    if "episodes" in report or "per_world" not in report:
        return report
    episodes = [{"goal": [report["benchmark"], w["world"]], "success": w["success"], "collision": w["collision"],
                 "timeout": w["timeout"], "time": w["time_s"]} for w in report["per_world"]]
    return {**report, "episodes": episodes, "metrics": {**report["metrics"], "pedestrian_collision_rate": None}}


def compare_reports(a_paths: list[pathlib.Path], b_paths: list[pathlib.Path]) -> list[dict]:
    """Paired comparison of evaluation JSONs (``bevnav eval --json``, world sets too; the i-th of A
    with the i-th of B, all pooled): one line as :func:`compare_runs`' (setting ``"given"``, collision model
    from the reports)."""
    if len(a_paths) != len(b_paths):
        raise UnpairedReports(f"{len(a_paths)} evaluations for A but {len(b_paths)} for B (the i-th of one is "
                              "paired with the i-th of the other)")
    # each report named by its file (a refusal says which pair was not played on the same episodes)
    a, b = ([{**episode_report(json.loads(pathlib.Path(p).read_text())), "checkpoint": str(p)} for p in paths]
            for paths in (a_paths, b_paths))
    models = sorted({r.get("collision_model", "disc") for r in [*a, *b]})
    return [{"setting": "given", "collision": "/".join(models), **paired_stats(a, b),
             "a": outcomes(a), "b": outcomes(b)}]


def compare_table(lines: list[dict]) -> list[str]:
    """:func:`compare_runs`' lines as a Markdown table."""
    out = ["| setting | collision | episodes | SR A | SR B | A - B [95%] | A only | B only | exact McNemar p | "
           "collisions A / B | time to goal A / B (s) |",
           "| --- | --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | --- | --- |"]
    for x in lines:
        lo, hi = x["diff_ci"]
        out.append(f"| {x['setting']} | {x['collision']} | {x['episodes']} | {x['sr_a']:.3f} | {x['sr_b']:.3f} | "
                   f"{x['sr_a'] - x['sr_b']:+.3f} [{lo:+.3f}, {hi:+.3f}] | "
                   f"{x['a_only']} | {x['b_only']} | {x['p']:.2g} | {x['a']['collision']:.3f} / "
                   f"{x['b']['collision']:.3f} | {x['a']['time to goal']:.1f} / {x['b']['time to goal']:.1f} |")
    return out
