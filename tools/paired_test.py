"""Compare two policies on the same fixed episodes: discordant successes and an exact McNemar test.

Every method meets the same episodes (``bevnav eval`` with one ``--seed``, ``--episodes`` and
``--num-envs``), so the per-episode outcomes pair up. A paired test uses that: only episodes one
policy solves and the other does not carry information, and under "no difference" each of
those is a fair coin (exact binomial = exact McNemar). Several settings' JSONs can be pooled.
A second line gives how each fails and succeeds over the pooled episodes: collisions, those
with a pedestrian, timeouts, the time to goal of the successes and the closest approach to a
pedestrian.

    python tools/paired_test.py --a docs/results/interim/bevnav-s0-lobby-p{5,10,15,20}-footprint.json \\
        --b docs/results/interim/sac-b-s0-lobby-p{5,10,15,20}-footprint.json

This is one training seed per policy: it says whether these two policies differ on this
episode distribution, not whether the methods do (that needs seeds: ``bevnav reproduce``).
``bevnav compare RUN ... --vs RUN ...`` does the same for run directories, every setting they
share at once.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

from bevnav.analysis.stats import mcnemar_exact
from bevnav.reproduce.paired import UnpairedReports, outcomes, paired_counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--a", nargs="+", required=True, help="bevnav eval JSONs of policy A (one per setting)")
    ap.add_argument("--b", nargs="+", required=True, help="the JSONs of policy B, in the same order")
    args = ap.parse_args()
    load = lambda paths: [json.loads(pathlib.Path(p).read_text()) for p in paths]
    a, b = load(args.a), load(args.b)
    try:
        c = paired_counts(a, b)
    except UnpairedReports as exc:
        raise SystemExit(f"paired_test: {exc}") from None
    n = sum(c.values())
    p = mcnemar_exact(c["a_only"], c["b_only"])
    print(f"{n} paired episodes: both {c['both']}, A only {c['a_only']}, B only {c['b_only']}, neither {c['neither']}; "
          f"SR A {(c['both'] + c['a_only']) / n:.3f}, B {(c['both'] + c['b_only']) / n:.3f}; exact McNemar p = {p:.3g}")
    oa, ob = outcomes(a), outcomes(b)
    print("A / B: " + ", ".join(f"{k} {oa[k]:.3g} / {ob[k]:.3g}" for k in oa))


if __name__ == "__main__":
    from bevnav.cli import run_tool

    sys.exit(run_tool(main))
