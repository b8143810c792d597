"""How hard are the auxiliary tasks? Each run's auxiliary losses beside their chance level.

An auxiliary loss shapes the encoder only while it has something left to learn. This reads the
``losses.csv`` of trained runs and reports, per auxiliary loss, its median over a window of
training (default: the second half) and the loss an encoder that knows nothing would get:

- InfoNCE losses (``tcl``, ``curl``, ``mlr``): ln(number of candidates), the cross-entropy of a
  uniform guess among the batch's keys (``batch_size`` rows for CURL, the rows that reach K
  steps ahead for TCL, about ``batch_size``; the masked steps of the batch for MLR, about
  ``batch_size * seq_len * mask_ratio``);
- SCL (1 - cos): 1.0, the expected value for unrelated directions.

``solved`` is 1 - median / chance: 0 when the loss is at chance, 1 when it is zero.

    python experiments/aux_difficulty.py runs/reproduce/bevnav-s0 runs/reproduce/curl-b-s0 [--json out.json]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from bevnav.runs import read_config  # noqa: E402


def chance_level(name: str, sac) -> float:
    """The loss of an encoder that knows nothing (module docstring)."""
    if name == "scl":
        return 1.0
    if name == "mlr":
        return math.log(sac.batch_size * sac.seq_len * 0.5)
    return math.log(sac.batch_size)  # tcl, curl: one positive among the batch's rows


def summarize(run: pathlib.Path, start: float = 0.5, stop: float = 1.0) -> dict:
    """Median of each auxiliary loss between fractions ``start`` and ``stop`` of the logged steps."""
    cfg = read_config(run)
    with (run / "losses.csv").open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise SystemExit(f"{run / 'losses.csv'}: no rows")
    last = float(rows[-1]["step"])
    window = [r for r in rows if start * last <= float(r["step"]) <= stop * last]
    out = {"run": str(run), "method": cfg.method, "shift": cfg.sac.shift, "k": cfg.sac.k,
           "steps": [float(window[0]["step"]), float(window[-1]["step"])], "losses": {}}
    for name in cfg.sac.aux:
        values = [float(r[f"{name}_loss"]) for r in window if r.get(f"{name}_loss")]
        if not values:
            continue
        median, chance = float(np.median(values)), chance_level(name, cfg.sac)
        out["losses"][name] = {"median": round(median, 4), "chance": round(chance, 3),
                               "solved": round(1.0 - median / chance, 3)}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=pathlib.Path, help="run directories (with losses.csv and config.toml)")
    p.add_argument("--start", type=float, default=0.5, help="window start, a fraction of the logged steps (0.5)")
    p.add_argument("--stop", type=float, default=1.0, help="window end, a fraction of the logged steps (1.0)")
    p.add_argument("--json", type=pathlib.Path, default=None, help="also write the results here")
    args = p.parse_args(argv)
    results = [summarize(run, args.start, args.stop) for run in args.runs]
    for r in results:
        for name, v in r["losses"].items():
            print(f"{r['run']}: {name} {v['median']:.4f} (chance {v['chance']:.3f}, solved {v['solved']:.1%}) "
                  f"over steps {r['steps'][0]:.0f}-{r['steps'][1]:.0f}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    from bevnav.cli import run_tool

    sys.exit(run_tool(main))
