"""The training-throughput benchmark as a script: same code and options as `bevnav bench train`
(prints JSON; `--json PATH` also writes it; `--help` lists the options). See bevnav/bench/train.py."""

import sys

from bevnav.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "train", *sys.argv[1:]]))
