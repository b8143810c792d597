"""``bevnav plot RUN [RUN ...] --out curves.png``: learning curves of training runs."""

from __future__ import annotations

import argparse
import pathlib

from bevnav.cli import UserError, output_paths
from bevnav.report import plot_curves

HELP = "plot learning curves (eval SR and return, training success, losses) of run directories"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", help="run directories written by `bevnav train`")
    p.add_argument("--out", default="curves.png", help="output PNG (default curves.png)")
    p.add_argument("--title", default=None)


def run(args: argparse.Namespace) -> int:
    for r in args.runs:
        if not (pathlib.Path(r) / "config.toml").exists():
            raise UserError(f"{r}: not a run directory (no config.toml)")
    output_paths(out=args.out)
    print(f"wrote {plot_curves(args.runs, args.out, args.title)}")
    return 0
