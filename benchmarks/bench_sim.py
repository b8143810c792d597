"""The sim benchmark as a script: same code and options as `bevnav bench sim` (prints JSON;
`--json PATH` also writes it; `--help` lists the options). See bevnav/bench/sim.py."""

import sys

from bevnav.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "sim", *sys.argv[1:]]))
