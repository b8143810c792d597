"""Copy the results table of docs/results/summary.md into README.md.

`bevnav reproduce all ... --report-only` writes docs/results/summary.md; this puts its table
between the README's `<!-- results table -->` and `<!-- end of results table -->` lines, so
the README's numbers are the command's. `--check` only says whether they agree (exit 1 if
not); tests/test_tools.py runs that check on the repository.

    python tools/readme_results.py [--summary docs/results/summary.md] [--readme README.md] [--check]
"""

from __future__ import annotations

import argparse
import pathlib
import sys

BEGIN, END = "<!-- results table -->", "<!-- end of results table -->"


def block(text: str, where: str) -> tuple[int, int]:
    """Start and end offsets of the text between the markers (the lines in between)."""
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < start:
        raise SystemExit(f"readme_results: {where}: no '{BEGIN}' ... '{END}' block")
    return start + len(BEGIN), end


def table_of(path: pathlib.Path) -> str:
    text = path.read_text()
    a, b = block(text, str(path))
    return text[a:b]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--summary", type=pathlib.Path, default=pathlib.Path("docs/results/summary.md"))
    ap.add_argument("--readme", type=pathlib.Path, default=pathlib.Path("README.md"))
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 when they differ")
    args = ap.parse_args(argv)
    for path in (args.summary, args.readme):
        if not path.is_file():
            raise SystemExit(f"readme_results: {path}: no such file")
    table = table_of(args.summary)
    readme = args.readme.read_text()
    a, b = block(readme, str(args.readme))
    if readme[a:b] == table:
        print(f"{args.readme}: its results table is {args.summary}'s")
        return 0
    if args.check:
        print(f"{args.readme}: its results table differs from {args.summary}'s "
              "(python tools/readme_results.py copies it)", file=sys.stderr)
        return 1
    args.readme.write_text(readme[:a] + table + readme[b:])
    print(f"{args.readme}: results table copied from {args.summary}")
    return 0


if __name__ == "__main__":
    from bevnav.cli import run_tool

    sys.exit(run_tool(main))
