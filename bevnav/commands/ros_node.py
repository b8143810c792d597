"""``bevnav ros-node``: drive a ROS robot with a trained policy (see :mod:`bevnav.ros.node`)."""

from __future__ import annotations

import argparse

from bevnav.cli import UserError, option
from bevnav.deploy.cloud import CloudConfig
from bevnav.deploy.policy import planners
from bevnav.robot.body import RobotConfig
from bevnav.ros.node import run_node

HELP = "drive a ROS robot with a trained policy (PointCloud2 + Odometry + goal -> Twist)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_argument_group("policy (exactly one)")
    src.add_argument("--checkpoint", help="policy.pt or checkpoint.pt of `bevnav train` (runs with torch)")
    src.add_argument("--onnx", help="graph of `bevnav export --onnx` (runs with onnxruntime, no torch)")
    src.add_argument("--scripted", action="store_true",
                     help="a goal seeker that ignores obstacles: for testing the wiring only")
    src.add_argument("--planner", choices=sorted(planners()), default=None,
                     help="a planner that needs no training: dwa, the Dynamic Window Approach local planner on the "
                          "same cloud, or the goal-seeker (as --scripted)")
    io = p.add_argument_group("topics and frames")
    io.add_argument("--cloud-topic", default="/camera/depth/points", help="sensor_msgs/PointCloud2 in")
    io.add_argument("--odom-topic", default="/odom", help="nav_msgs/Odometry in")
    io.add_argument("--goal-topic", default="/move_base_simple/goal",
                    help="geometry_msgs/PoseStamped in, in the odometry frame (or any frame with --tf)")
    io.add_argument("--cmd-topic", default="/cmd_vel", help="geometry_msgs/Twist out")
    io.add_argument("--plan-topic", default="/move_base/NavfnROS/plan",
                    help="nav_msgs/Path in, the global plan to the goal (read with --subgoals)")
    io.add_argument("--subgoals", type=float, default=0.0, metavar="M",
                    help="hand the policy the point M metres along the latest plan instead of the goal, as "
                         "bevnav train/eval --subgoals do (0: the goal; the default)")
    io.add_argument("--base-frame", default="base_link", help="the robot frame the policy sees (REP-103)")
    io.add_argument("--camera-pose", default=None, metavar="'X Y Z ROLL PITCH YAW'",
                    help="static pose of the cloud's frame in base_link (radians, 'pi' allowed); default: "
                         "an optical frame at (0, 0, 0.35) looking forward, '0 0 0.35 -pi/2 0 -pi/2'")
    io.add_argument("--tf", action="store_true",
                    help="take the cloud-frame -> base frame transform (and goal frames) from /tf, /tf_static")
    io.add_argument("--name", default="bevnav_node", help="ROS node name")
    c = CloudConfig()
    cl = p.add_argument_group("cloud (defaults: the simulated D435)")
    cl.add_argument("--num-points", type=int, default=c.num_points)
    cl.add_argument("--min-range", type=float, default=c.min_range)
    cl.add_argument("--max-range", type=float, default=c.max_range)
    cl.add_argument("--range-axis", choices=("z", "norm"), default=c.range_axis,
                    help="range = z of the cloud frame (a camera's optical depth) or the distance (lidar)")
    cl.add_argument("--floor-z", type=float, default=c.floor_z, help="points below this base_link z are floor")
    r = RobotConfig()
    s = p.add_argument_group("control and safety")
    s.add_argument("--rate", type=float, default=10.0, help="Hz (the env's control period is 0.1 s)")
    s.add_argument("--watchdog", type=float, default=0.5, help="s without cloud or odometry before stopping")
    s.add_argument("--goal-radius", type=float, default=0.2, help="m; stop there and wait for a new goal")
    s.add_argument("--max-v", type=float, default=r.max_v, help="m/s at action +1 (the env's)")
    s.add_argument("--max-w", type=float, default=r.max_w, help="rad/s at action +-1 (the env's)")
    s.add_argument("--threads", type=int, default=1, help="CPU threads for the policy")
    s.add_argument("--seed", type=int, default=0, help="seed of the cloud sampling")
    s.add_argument("--log-every", type=float, default=10.0, help="s between latency log lines")


def run(args: argparse.Namespace) -> int:
    for name in ("rate", "watchdog", "max_v", "max_w"):
        if not getattr(args, name) > 0:
            raise UserError(f"{option(name)}: must be > 0, got {getattr(args, name)}")
    for name in ("goal_radius", "subgoals"):
        if getattr(args, name) < 0:
            raise UserError(f"{option(name)}: must be >= 0, got {getattr(args, name)}")
    return run_node(args)
