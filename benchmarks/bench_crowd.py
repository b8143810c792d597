"""The crowd benchmark as a script: same code and options as `bevnav bench crowd` (prints JSON;
`--json PATH` also writes it; `--help` lists the options). See bevnav/bench/crowd.py."""

import sys

from bevnav.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "crowd", *sys.argv[1:]]))
