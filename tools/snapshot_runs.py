"""Copy the small artifacts of training runs into the repo (so a later session, on a new
machine, can look at them and resume) and plot their learning curves.

    python tools/snapshot_runs.py runs/bevnav-square-s0 runs/sac-b-square-s0 --curves docs/curves_square.png

Copies config.toml, the CSV logs, checkpoint.pt and policy.pt (not the replay buffer, which is
hundreds of MB) to artifacts/runs/<name>/. Resume with
``cp -r artifacts/runs/<name> runs/ && bevnav train --resume runs/<name>``: the replay buffer
refills from the resumed policy.
"""

from __future__ import annotations

import argparse
import pathlib
import shutil

FILES = ("config.toml", "eval.csv", "train.csv", "losses.csv", "checkpoint.pt", "policy.pt")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--dest", default="artifacts/runs")
    ap.add_argument("--curves", default=None, help="also write learning curves here (PNG)")
    args = ap.parse_args()
    for run in map(pathlib.Path, args.runs):
        dst = pathlib.Path(args.dest) / run.name
        dst.mkdir(parents=True, exist_ok=True)
        for f in FILES:
            if (run / f).exists():
                shutil.copy2(run / f, dst / f)
        print(f"{run} -> {dst}")
    if args.curves:
        from bevnav.report import plot_curves

        print("wrote", plot_curves(args.runs, args.curves, title="Square-World, cpu preset, seed 0"))


if __name__ == "__main__":
    main()
