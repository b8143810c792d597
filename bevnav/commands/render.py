"""``bevnav render``: a picture of a world, or a video of a scripted robot driving in it.

Examples::

    bevnav render --world lobby --pedestrians 20 --out lobby.png
    bevnav render --world square --steps 50 --out square.png          # drive 50 steps first
    bevnav render --world square --video square.mp4 --steps 200 --driver goal
    bevnav render --world my_world.toml --sensor vlp16 --video run.gif --steps 100 --driver random

The drivers are scripted, not learned: ``goal`` steers at the goal heading and slows down
near it (it ignores obstacles, so it collides now and then); ``random`` draws uniform random
actions. An episode that ends (goal, collision, timeout) is reset and the drive goes on.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

from bevnav.cli import UserError, add_spec_arguments, spec_from_args
from bevnav.deploy.policy import GoalSeeker

HELP = "draw a world (top-down + point cloud) to PNG, or drive it and record a video"
IMAGE_EXTS = (".png", ".jpg", ".jpeg")
VIDEO_EXTS = (".mp4", ".gif")
DRIVERS = ("goal", "random")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # the task's flags, from bevnav.task.EnvSpec (past clouds: as a policy trained with them sees them)
    add_spec_arguments(parser, ("world", "pedestrians", "sensor", "collision", "max_steps", "cloud_history",
                                "history_stride", "history_points"))
    parser.add_argument("--seed", type=int, default=0, help="seed of the episodes (and of the random driver)")
    parser.add_argument("--out", metavar="PATH", help=f"write a picture ({', '.join(IMAGE_EXTS)})")
    parser.add_argument("--video", metavar="PATH", help=f"record a video ({', '.join(VIDEO_EXTS)})")
    parser.add_argument("--steps", type=int, default=None,
                        help="control steps (0.1 s) to drive: before the picture (default 0) or recorded (default 200)")
    parser.add_argument("--driver", choices=DRIVERS, default="goal", help="who drives (default: goal)")
    parser.add_argument("--fps", type=float, default=10.0, help="video frame rate (default 10 = real time)")
    parser.add_argument("--size", type=int, nargs=2, default=(1280, 640), metavar=("W", "H"),
                        help="frame size in pixels (default 1280 640)")


def _check_args(args: argparse.Namespace) -> None:
    if args.out is None and args.video is None:
        raise UserError("nothing to write: give --out PICTURE.png or --video VIDEO.mp4|.gif")
    if args.out is not None and pathlib.Path(args.out).suffix.lower() not in IMAGE_EXTS:
        raise UserError(f"--out: unsupported picture format {args.out!r} (use {', '.join(IMAGE_EXTS)})")
    if args.video is not None and pathlib.Path(args.video).suffix.lower() not in VIDEO_EXTS:
        raise UserError(f"--video: unsupported video format {args.video!r} (use {', '.join(VIDEO_EXTS)})")
    if args.steps is not None and args.steps < 0:
        raise UserError(f"--steps: must be >= 0, got {args.steps}")
    if args.video is not None and args.steps == 0:
        raise UserError("--steps: a video needs at least 1 step, got 0")
    spec_from_args(args)  # a bad count: one line naming its flag, before any work
    if not args.fps > 0:
        raise UserError(f"--fps: must be positive, got {args.fps}")
    if min(args.size) < 200:
        raise UserError(f"--size: frames must be at least 200 x 200 pixels, got {args.size[0]} x {args.size[1]}")
    if args.video is not None and (args.size[0] % 2 or args.size[1] % 2):
        raise UserError(f"--size: a video needs even sides, got {args.size[0]} x {args.size[1]}")


class _Drive:
    """An env driven by a scripted driver; resets itself when an episode ends."""

    def __init__(self, args: argparse.Namespace):
        from bevnav.envs import make_env
        from bevnav.sim.render import Renderer

        self.env = make_env(spec_from_args(args), seed=args.seed)
        self.renderer = Renderer(self.env.world, size=tuple(args.size),
                                 goal_radius=self.env.core.reward_cfg.goal_radius)
        self.driver = args.driver
        self.seeker = GoalSeeker()  # --driver goal: the scripted goal-seeker of evaluation and ros-node
        self.rng = np.random.default_rng(args.seed)
        self.obs, _ = self.env.reset()
        self.episodes = {"success": 0, "collision": 0, "timeout": 0}

    def step(self) -> None:
        if self.driver == "goal":
            action = self.seeker(None, self.obs["goal"], None).astype(np.float32)
        else:
            action = self.rng.uniform(-1.0, 1.0, 2).astype(np.float32)
        self.obs, _, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            key = "success" if info["is_success"] else "collision" if info["collision"] else "timeout"
            self.episodes[key] += 1
            self.obs, _ = self.env.reset()

    def frame(self) -> np.ndarray:
        return self.renderer.draw(0, self.obs["points"], self.env.core.trajectories[0])

    def close(self) -> None:
        self.renderer.close()
        self.env.close()


def _open_video(path: pathlib.Path, fps: float):
    import imageio.v2 as imageio

    if path.suffix.lower() == ".gif":
        return imageio.get_writer(path, mode="I", duration=1000.0 / fps, loop=0)
    # 1280 x 640 is divisible by 16; other sizes only need even sides (libx264 yuv420p)
    return imageio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=2,
                              ffmpeg_log_level="error")


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    for p in (args.out, args.video):
        if p is not None:
            parent = pathlib.Path(p).parent
            if parent.exists() and not parent.is_dir():
                raise UserError(f"cannot write {p!r}: {str(parent)!r} is not a folder")
    drive = _Drive(args)  # bad worlds / pedestrian counts raise ScenarioError here
    try:
        if args.video is not None:
            from tqdm import tqdm

            path = pathlib.Path(args.video)
            path.parent.mkdir(parents=True, exist_ok=True)
            steps = 200 if args.steps is None else args.steps
            writer = _open_video(path, args.fps)
            try:
                writer.append_data(drive.frame())
                for _ in tqdm(range(steps), desc=f"render {path.name}", unit="frame", leave=False):
                    drive.step()
                    writer.append_data(drive.frame())
            finally:
                writer.close()
            ep = ", ".join(f"{n} {k}" for k, n in drive.episodes.items() if n) or "no episode ended"
            print(f"wrote {path} ({steps + 1} frames at {args.fps:g} fps; {ep})", file=sys.stderr)
            if args.out is None:
                return 0
        else:
            for _ in range(args.steps or 0):
                drive.step()
        import imageio.v3 as iio

        path = pathlib.Path(args.out)
        path.parent.mkdir(parents=True, exist_ok=True)
        iio.imwrite(path, drive.frame())
        print(f"wrote {path}", file=sys.stderr)
        return 0
    finally:
        drive.close()
