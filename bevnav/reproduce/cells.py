"""The cells of the reports' tables: one row's metrics over its seeds (mean and Student's t
interval, or one seed's episode interval) and how a cell prints them, beside the paper's."""

from __future__ import annotations

import math

import numpy as np

from bevnav.reproduce.tables import METRICS, Row

DIGITS = {"sr": 2, "velocity": 2, "spl": 2, "reward": 1}


def seed_interval(values: list[float], level: float = 0.95) -> tuple[float, float]:
    """Mean and the half-width of Student's t interval over per-seed values (NaN for n < 2)."""
    from scipy import stats

    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], np.float64)
    if len(x) == 0:
        return float("nan"), float("nan")
    if len(x) < 2:
        return float(x[0]), float("nan")
    half = stats.t.ppf(0.5 + level / 2, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x))
    return float(x.mean()), float(half)

def row_results(reports: dict[int, dict]) -> dict:
    """Per-seed metrics of one row from its evaluation reports (seed -> report, as
    :func:`row_reports` gives); ``seeds`` counts them."""
    reports = list(reports.values())
    out = {"seeds": len(reports), "steps": sorted({r["policy_step"] for r in reports})}
    for m in METRICS:
        vals = [r["metrics"].get(m) for r in reports]
        vals = [float("nan") if v is None else float(v) for v in vals]
        mean, half = seed_interval(vals)
        if len(reports) == 1:  # the episode-level interval, which need not be symmetric
            half = episode_interval(reports[0]["metrics"], m)
        out[m] = (mean, half)
        out[f"{m}_per_seed"] = vals
    return out

def num_or_nan(v) -> float:
    return float("nan") if v is None else float(v)


def episode_interval(metrics: dict, name: str):
    """``(lo, hi)`` of one evaluation's ``<name>_ci``, or NaN when it has none."""
    lo, hi = metrics.get(f"{name}_ci") or (None, None)
    return (lo, hi) if lo is not None and hi is not None else float("nan")

#: up to this many seeds a cell also lists each seed's value (a t-interval over 2 or 3 values is wide)
LIST_SEEDS_UP_TO = 5


def format_cell(mean: float, spread, digits: int, per_seed: list[float] | None = None) -> str:
    """``mean ± half`` (seeds; with each seed's value in brackets for a few seeds) or
    ``mean [lo, hi]`` (one seed's episode interval)."""
    if not math.isfinite(mean):
        return "–"
    s = f"{mean:.{digits}f}"
    if isinstance(spread, tuple):
        return s + f" [{spread[0]:.{digits}f}, {spread[1]:.{digits}f}]"
    s += f" ± {spread:.{digits}f}" if math.isfinite(spread) else ""
    if per_seed and 2 <= len(per_seed) <= LIST_SEEDS_UP_TO:
        s += " (" + ", ".join(f"{v:.{digits}f}" for v in per_seed) + ")"
    return s


def paper_cell(row: Row, metric: str) -> str:
    """The paper's number for a row's metric, or "–" for a row beyond the paper's tables."""
    return f"{row.paper[metric]:.{DIGITS[metric]}f}" if row.in_paper else "–"


def seed_cell(values: list[float], digits: int = 2) -> str:
    """Mean ± t-interval over the seeds with a value (each listed), or the one value, or "–"."""
    values = [v for v in values if math.isfinite(v)]
    mean, half = seed_interval(values)
    return format_cell(mean, half, digits, values)
