"""Crowd step speed vs PySocialForce (JSON on stdout); same code as ``bevnav bench crowd``.

    .venv/bin/python benchmarks/bench_crowd.py --pedestrians 20 --steps 50 --repeats 5
"""

import argparse
import json

from bevnav.bench import crowd

if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="bench_crowd.py", description=__doc__.splitlines()[0])
    crowd.add_arguments(parser)
    print(json.dumps(crowd.run(parser.parse_args()), indent=2))
