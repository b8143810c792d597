"""Compare two policies on the same fixed episodes: discordant successes and an exact McNemar test.

Every method meets the same episodes (``bevnav eval`` with one ``--seed``, ``--episodes`` and
``--num-envs``), so the per-episode outcomes pair up. A paired test uses that: only episodes one
policy solves and the other does not carry information, and under "no difference" each of
those is a fair coin (exact binomial = exact McNemar). Several settings' JSONs can be pooled.

    python tools/paired_test.py --a docs/results/interim/bevnav-s0-lobby-p{5,10,15,20}-footprint.json \\
        --b docs/results/interim/sac-b-s0-lobby-p{5,10,15,20}-footprint.json

This is one training seed per policy: it says whether these two policies differ on this
episode distribution, not whether the methods do (that needs seeds: ``bevnav reproduce``).
"""

from __future__ import annotations

import argparse
import json
import pathlib


def paired_counts(a_reports: list[dict], b_reports: list[dict]) -> dict:
    """Counts over paired episodes: both succeed, only a, only b, neither. Raises SystemExit when
    the reports were not played on the same episodes."""
    if len(a_reports) != len(b_reports):
        raise SystemExit(f"paired_test: {len(a_reports)} reports for --a but {len(b_reports)} for --b")
    counts = {"both": 0, "a_only": 0, "b_only": 0, "neither": 0}
    for ra, rb in zip(a_reports, b_reports):
        ea, eb = ra["episodes"], rb["episodes"]
        if [e["goal"] for e in ea] != [e["goal"] for e in eb]:
            raise SystemExit(f"paired_test: {ra.get('checkpoint')} and {rb.get('checkpoint')} were not played on "
                             "the same episodes (seed, episode count and env count must match)")
        for x, y in zip(ea, eb):
            key = ("both" if y["success"] else "a_only") if x["success"] else ("b_only" if y["success"] else "neither")
            counts[key] += 1
    return counts


def mcnemar_exact(a_only: int, b_only: int) -> float:
    """Two-sided exact McNemar p-value (binomial test of the discordant pairs at 1/2)."""
    from scipy.stats import binomtest

    n = a_only + b_only
    return 1.0 if n == 0 else float(binomtest(a_only, n, 0.5).pvalue)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--a", nargs="+", required=True, help="bevnav eval JSONs of policy A (one per setting)")
    ap.add_argument("--b", nargs="+", required=True, help="the JSONs of policy B, in the same order")
    args = ap.parse_args()
    load = lambda paths: [json.loads(pathlib.Path(p).read_text()) for p in paths]
    c = paired_counts(load(args.a), load(args.b))
    n = sum(c.values())
    p = mcnemar_exact(c["a_only"], c["b_only"])
    print(f"{n} paired episodes: both {c['both']}, A only {c['a_only']}, B only {c['b_only']}, neither {c['neither']}; "
          f"SR A {(c['both'] + c['a_only']) / n:.3f}, B {(c['both'] + c['b_only']) / n:.3f}; exact McNemar p = {p:.3g}")


if __name__ == "__main__":
    main()
