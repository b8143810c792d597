"""Copy the results tables of docs/results/summary.md into README.md.

`bevnav reproduce all ... --report-only` writes docs/results/summary.md; this puts each of its
tables between the README's lines of the same markers (`<!-- results table -->` ...
`<!-- end of results table -->`, which the README must have; the aggregate, paired and compute
tables' where it has their markers), so the README's numbers are the command's. `--check` only says whether they agree (exit 1 if not); tests/test_tools.py runs
that check on the repository.

    python tools/readme_results.py [--summary docs/results/summary.md] [--readme README.md] [--check]
"""

from __future__ import annotations

import argparse
import pathlib
import sys

BLOCKS = ("results table", "aggregate table", "paired table", "compute table")  # each between <!-- NAME --> and <!-- end of NAME -->


def markers(name: str) -> tuple[str, str]:
    return f"<!-- {name} -->", f"<!-- end of {name} -->"


def block(text: str, where: str, name: str = BLOCKS[0]) -> tuple[int, int] | None:
    """Start and end offsets of the text between a block's markers (the lines in between);
    None when ``text`` has neither marker, an error when it has one without the other."""
    begin, end = markers(name)
    start, stop = text.find(begin), text.find(end)
    if start < 0 and stop < 0:
        return None
    if start < 0 or stop < start:
        raise SystemExit(f"readme_results: {where}: no '{begin}' ... '{end}' block")
    return start + len(begin), stop


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--summary", type=pathlib.Path, default=pathlib.Path("docs/results/summary.md"))
    ap.add_argument("--readme", type=pathlib.Path, default=pathlib.Path("README.md"))
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 when they differ")
    args = ap.parse_args(argv)
    for path in (args.summary, args.readme):
        if not path.is_file():
            raise SystemExit(f"readme_results: {path}: no such file")
    summary, readme = args.summary.read_text(), args.readme.read_text()
    differ = []
    for name in BLOCKS:
        src = block(summary, str(args.summary), name)
        if src is None:
            if name == BLOCKS[0]:
                raise SystemExit(f"readme_results: {args.summary}: no '{markers(name)[0]}' block")
            continue
        dst = block(readme, str(args.readme), name)
        if dst is None:
            if name == BLOCKS[0]:  # the README carries the results table; the other tables where it has their markers
                raise SystemExit(f"readme_results: {args.readme}: no '{markers(name)[0]}' ... '{markers(name)[1]}' block")
            continue
        if readme[dst[0]:dst[1]] != summary[src[0]:src[1]]:
            differ.append(name)
            readme = readme[:dst[0]] + summary[src[0]:src[1]] + readme[dst[1]:]
    if not differ:
        print(f"{args.readme}: its tables are {args.summary}'s")
        return 0
    if args.check:
        print(f"{args.readme}: its {' and '.join(differ)} differ from {args.summary}'s "
              "(python tools/readme_results.py copies them)", file=sys.stderr)
        return 1
    args.readme.write_text(readme)
    print(f"{args.readme}: {' and '.join(differ)} copied from {args.summary}")
    return 0


if __name__ == "__main__":
    from bevnav.cli import run_tool

    sys.exit(run_tool(main))
