"""The encoders benchmark as a script: same code and options as `bevnav bench encoders` (prints JSON;
`--json PATH` also writes it; `--help` lists the options). See bevnav/bench/encoders.py."""

import sys

from bevnav.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "encoders", *sys.argv[1:]]))
