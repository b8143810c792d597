"""``bevnav bench NAME``: run one of the benchmarks in ``bevnav/bench/`` (JSON output).

Each benchmark module ``bevnav.bench.<name>`` defines ``add_arguments(parser)`` and
``run(args) -> dict``; their results live in ``benchmarks/results/``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

HELP = "run a benchmark (sim, crowd, encoders, learner, train, learning, onnx) and print its JSON"
BENCHMARKS = ("sim", "crowd", "encoders", "learner", "train", "learning", "onnx")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=BENCHMARKS, help="which benchmark")
    parser.add_argument("rest", nargs=argparse.REMAINDER,
                        help="the benchmark's options, e.g. --json out.json --quick (see `bevnav bench NAME --help`)")


def run(args: argparse.Namespace) -> int:
    module = importlib.import_module(f"bevnav.bench.{args.name}")
    sub = argparse.ArgumentParser(prog=f"bevnav bench {args.name}", description=module.__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    sub.add_argument("--json", metavar="PATH", nargs="?", const="-", default="-",
                     help="write the JSON result to PATH (default: stdout only)")
    module.add_arguments(sub)
    opts = sub.parse_args(args.rest)
    result = module.run(opts)
    write_json(result, opts.json)
    return 0


def write_json(result: dict, path: str) -> None:
    text = json.dumps(result, indent=2)
    if path == "-":
        print(text)
    else:
        import pathlib

        p = pathlib.Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text + "\n")
        print(text)
        print(f"wrote {p}", file=sys.stderr)
