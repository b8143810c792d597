"""Simulator benchmark (same as ``bevnav bench sim``): prints JSON. See bevnav/bench/sim.py."""

import argparse
import json

from bevnav.bench import sim

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=sim.__doc__)
    sim.add_arguments(parser)
    parser.add_argument("--json", metavar="PATH", help="also write the JSON here")
    args = parser.parse_args()
    result = sim.run(args)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
