"""Encoder latency benchmark; prints JSON. Same code as `bevnav bench encoders`.

    python benchmarks/bench_encoders.py [--quick] [--device cuda]
"""

import argparse
import json

from bevnav.bench import encoders

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    encoders.add_arguments(parser)
    print(json.dumps(encoders.run(parser.parse_args()), indent=2))
