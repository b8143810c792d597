"""``bevnav map``: a world as a ROS map_server map (``map.yaml`` + ``map.pgm``).

Examples::

    bevnav map --world square --out maps/square.yaml                 # Square-World, 5 cm pixels
    bevnav map --world lobby --out maps/lobby.yaml --resolution 0.1
    bevnav eval --pretrained --world maps/square.yaml                # the map back as a world

The map holds the obstacles that reach below the robot (0.4 m); its ``bevnav:`` table keeps
the world's episodes (spawn, random boxes), its pedestrian routes and the obstacles' height,
which ``map_server`` ignores and ``bevnav`` reads back (:func:`bevnav.sim.occupancy.write_map`).
"""

from __future__ import annotations

import argparse
import pathlib

from bevnav.cli import UserError

HELP = "write a world as a ROS map_server map (YAML + PGM) that bevnav reads back as a world"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world", default="square",
                        help="square, lobby, a scenario TOML, barn:N or proc:FAMILY:SEED (default square)")
    parser.add_argument("--out", required=True, metavar="MAP.yaml", help="the map's YAML; the PGM is written beside it")
    parser.add_argument("--resolution", type=float, default=0.05, help="metres per pixel (default 0.05)")


def run(args: argparse.Namespace) -> int:
    from bevnav.sim.occupancy import MAP_SUFFIXES, write_map
    from bevnav.sim.scenario import load_scenario

    out = pathlib.Path(args.out)
    if out.suffix.lower() not in MAP_SUFFIXES:
        raise UserError(f"--out {args.out}: a map's file ends in .yaml")
    if not args.resolution > 0:
        raise UserError(f"--resolution {args.resolution}: must be positive")
    scenario = load_scenario(args.world)
    pgm = write_map(scenario, out, args.resolution)
    print(f"wrote {out} and {pgm}: {scenario.name} at {args.resolution} m per pixel")
    return 0
