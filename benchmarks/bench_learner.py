"""The learner benchmark as a script: same code and options as `bevnav bench learner` (prints JSON;
`--json PATH` also writes it; `--help` lists the options). See bevnav/bench/learner.py."""

import sys

from bevnav.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "learner", *sys.argv[1:]]))
