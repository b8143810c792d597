"""Success rates aggregated over settings and seeds, with intervals that count the seeds.

A table gives one cell per setting; a reader comparing methods wants one number per method and
an honest idea of how much it would move with other seeds. We follow Agarwal et al. (2021),
*Deep Reinforcement Learning at the Edge of the Statistical Precipice* (NeurIPS), as its
library rliable does:

* a method's scores are one SR per (run, setting): each seed's run evaluated on the setting's
  fixed episodes;
* the **interquartile mean** (IQM) of all of them (the mean of the middle 50 %, robust to one
  seed that failed or one easy setting) and their mean;
* 95 % **stratified bootstrap** intervals: each setting's runs are redrawn with replacement, as
  many as it has, so the interval is over seeds within settings (episode noise enters through
  each run's score);
* the **probability of improvement** P(A > B): for each setting the chance that a run of A
  scores above a run of B (ties count half; the Mann-Whitney U over all pairs of runs divided
  by their number), averaged over settings, with the same bootstrap of both methods' runs.

Unlike the paired McNemar tests of :mod:`bevnav.reproduce.paired`, which pool the episodes of
the seeds both methods have and so ask whether *these* trained policies differ, these numbers
move with the seeds: with two or three seeds a setting's runs can only be redrawn a few ways,
so the intervals are coarse, and they narrow as seeds are added.

Why not rliable itself: its latest release (1.2.0, 2024) needs ``arch < 8``, and arch 7 fails
to import with pandas 3 (``TypeError`` in ``deprecate_kwarg``), besides pulling pandas,
statsmodels and seaborn for three statistics. The definitions here are rliable's
(``metrics.aggregate_iqm``, ``StratifiedBootstrap``, ``metrics.probability_of_improvement``),
percentile intervals, checked against hand-computed cases in ``tests/test_aggregate.py``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

Scores = Sequence[np.ndarray]  # one 1-d array per setting: the SR of each run there

#: bootstrap resamples and their generator's seed: a report's intervals are the same every time
REPS, SEED = 2000, 0


def iqm(scores: np.ndarray, axis: int | None = None) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50 % (``scipy.stats.trim_mean`` cutting 25 %
    at each end, as rliable's ``aggregate_iqm``; with fewer than 4 values nothing is cut)."""
    from scipy.stats import trim_mean

    return trim_mean(scores, 0.25, axis=axis)


def _resample(scores: Scores, reps: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``reps`` stratified resamples: per setting a (reps, n) array of its runs drawn with
    replacement."""
    return [s[rng.integers(0, len(s), size=(reps, len(s)))] for s in scores]


def _check(scores: Scores, what: str) -> list[np.ndarray]:
    scores = [np.asarray(s, np.float64).ravel() for s in scores]
    if not scores or any(len(s) == 0 for s in scores):
        raise ValueError(f"{what}: every setting needs at least one run's score")
    return scores


def interval_estimate(scores: Scores, statistic: Callable[[np.ndarray], np.ndarray], reps: int = REPS,
                      level: float = 0.95, seed: int = SEED) -> tuple[float, float, float]:
    """``statistic`` of all runs' scores pooled over settings, with its stratified bootstrap
    percentile interval: (point, low, high). ``statistic`` maps a (rows, n) array to (rows,).
    With one run in some setting the bounds are NaN: that setting's seed-to-seed spread is
    unknown, and a bootstrap that cannot redraw it would give a falsely narrow interval."""
    scores = _check(scores, "interval_estimate")
    point = float(statistic(np.concatenate(scores)[None])[0])
    if min(len(s) for s in scores) < 2:
        return point, math.nan, math.nan
    boot = statistic(np.concatenate(_resample(scores, reps, np.random.default_rng(seed)), axis=1))
    lo, hi = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2])
    return point, float(lo), float(hi)


def _poi(x: list[np.ndarray], y: list[np.ndarray]) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 per row, averaged over settings; x[i], y[i]: (rows, n_i), (rows, m_i)."""
    per_setting = []
    for a, b in zip(x, y):
        a, b = a[:, :, None], b[:, None, :]
        per_setting.append(((a > b) + 0.5 * (a == b)).mean(axis=(1, 2)))
    return np.mean(per_setting, axis=0)


def probability_of_improvement(x: Scores, y: Scores, reps: int = REPS, level: float = 0.95,
                               seed: int = SEED) -> tuple[float, float, float]:
    """P(a run of X scores above a run of Y in a setting), averaged over settings, with both
    methods' runs redrawn within each setting: (point, low, high), the bounds NaN when either
    has a single run in some setting. ``x`` and ``y`` list the same settings in the same order."""
    x, y = _check(x, "probability_of_improvement"), _check(y, "probability_of_improvement")
    if len(x) != len(y):
        raise ValueError(f"probability_of_improvement: {len(x)} settings for X but {len(y)} for Y")
    point = float(_poi([s[None] for s in x], [s[None] for s in y])[0])
    if min(len(s) for s in x + y) < 2:  # as in interval_estimate: no spread to redraw
        return point, math.nan, math.nan
    rng = np.random.default_rng(seed)
    boot = _poi(_resample(x, reps, rng), _resample(y, reps, rng))
    lo, hi = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2])
    return point, float(lo), float(hi)


@dataclasses.dataclass
class MethodAggregate:
    """One configuration's aggregate over a group's settings."""

    label: str
    runs: int  # scores pooled: (runs, setting) pairs
    seeds: tuple[int, ...]  # runs per setting, in the group's setting order
    iqm: tuple[float, float, float]
    mean: tuple[float, float, float]
    improvement: tuple[float, float, float] | None  # P(reference > this); None for the reference


def aggregate(scores: dict[str, Scores], reference: str | None) -> list[MethodAggregate]:
    """:class:`MethodAggregate` of each configuration (``label -> scores per setting``, every one
    over the same settings), with ``P(reference > it)`` when ``reference`` is among them."""
    out = []
    for label, s in scores.items():
        s = _check(s, label)
        imp = (probability_of_improvement(scores[reference], s)
               if reference in scores and label != reference else None)
        out.append(MethodAggregate(label, sum(len(v) for v in s), tuple(len(v) for v in s),
                                   interval_estimate(s, lambda a: iqm(a, axis=1)),
                                   interval_estimate(s, lambda a: a.mean(axis=1)), imp))
    return out


def format_estimate(est: tuple[float, float, float] | None, digits: int = 2) -> str:
    """``0.81 [0.75, 0.86]``; the point alone when it has no interval; "–" for none."""
    if est is None or not math.isfinite(est[0]):
        return "–"
    p, lo, hi = est
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return f"{p:.{digits}f}"
    return f"{p:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"
