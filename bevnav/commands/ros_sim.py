"""``bevnav ros-sim``: the embedded simulator as a ROS node (see :mod:`bevnav.ros.sim`)."""

from __future__ import annotations

import argparse

from bevnav.cli import UserError, add_spec_arguments
from bevnav.ros.sim import run_sim


def _floats(n: int, what: str):
    def parse(text: str):
        try:
            vals = [float(v) for v in text.replace(",", " ").split()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what}: expected {n} numbers, got {text!r}") from None
        if len(vals) != n:
            raise argparse.ArgumentTypeError(f"{what}: expected {n} numbers, got {text!r}")
        return tuple(vals)

    return parse


HELP = "the embedded simulator as a ROS node (PointCloud2, Odometry, markers; takes Twist)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_spec_arguments(p, ("world", "pedestrians", "sensor", "collision"))  # bevnav.task.EnvSpec's
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--start", type=_floats(3, "--start"), default=None, metavar="'X Y YAW'",
                   help="fix every episode's start")
    p.add_argument("--goal", type=_floats(2, "--goal"), default=None, metavar="'X Y'", help="fix every episode's goal")
    p.add_argument("--rate", type=float, default=10.0, help="steps of 0.1 s per wall-clock second (10: real time)")
    p.add_argument("--lockstep", action="store_true", help="one step per Twist received instead of a clock")
    p.add_argument("--cmd-timeout", type=float, default=0.5, help="s a Twist is held (real-time mode)")
    p.add_argument("--organized", action="store_true", help="publish the cloud as a rows x columns image, NaN = no return")
    p.add_argument("--cloud-topic", default="/camera/depth/points")
    p.add_argument("--odom-topic", default="/odom")
    p.add_argument("--cmd-topic", default="/cmd_vel")
    p.add_argument("--goal-topic", default="/move_base_simple/goal")
    p.add_argument("--odom-frame", default="odom")
    p.add_argument("--base-frame", default="base_link")
    p.add_argument("--camera-frame", default="camera_depth_optical_frame")
    p.add_argument("--name", default="bevnav_sim", help="ROS node name (its services and topics live under it)")


def run(args: argparse.Namespace) -> int:
    if not args.rate > 0:
        raise UserError(f"--rate: must be > 0, got {args.rate}")
    try:
        return run_sim(args)
    except ValueError as exc:  # a bad world, sensor or start/goal
        raise UserError(str(exc).splitlines()[0]) from None
