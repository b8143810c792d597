"""Learner benchmark (same as ``bevnav bench learner``): prints JSON. See bevnav/bench/learner.py."""

import argparse
import json

from bevnav.bench import learner

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=learner.__doc__)
    learner.add_arguments(parser)
    parser.add_argument("--json", metavar="PATH", help="also write the JSON here")
    args = parser.parse_args()
    result = learner.run(args)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
