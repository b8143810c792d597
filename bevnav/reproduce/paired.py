"""Paired comparisons of two policies on the same fixed episodes (exact McNemar).

Every method meets the same episodes (one episode-set seed, episode count and env count), so the
per-episode outcomes pair up. Only the episodes one policy solves and the other does not carry
information, and under "no difference" each of those is a fair coin: the exact binomial test
of the discordant pairs at 1/2 is the exact McNemar test. Pooling several seeds' (or settings')
pairs asks whether these trained policies differ on this episode distribution; how much a
method's result moves from seed to seed is what the t-interval over seeds measures, not this.
"""

from __future__ import annotations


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


def mcnemar_exact(a_only: int, b_only: int) -> float:
    """Two-sided exact McNemar p-value (binomial test of the discordant pairs at 1/2)."""
    from scipy.stats import binomtest

    n = a_only + b_only
    return 1.0 if n == 0 else float(binomtest(a_only, n, 0.5).pvalue)
