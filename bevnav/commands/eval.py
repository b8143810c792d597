"""``bevnav eval CHECKPOINT``: the paper's metrics on a fixed episode set, with 95% intervals."""

from __future__ import annotations

import argparse
import json
import pathlib

from bevnav.analysis.figures import plot_trajectories
from bevnav.cli import UserError, add_spec_arguments, given_spec_fields, output_paths, require_positive
from bevnav.deploy.policy import planners
from bevnav.pretrained import pretrained_path

HELP = "evaluate a policy: SR, velocity, SPL, reward (+ CIs) on a fixed episode set; JSON, plot, video"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", nargs="?", default=None, help="policy.pt or checkpoint.pt written by `bevnav train`")
    p.add_argument("--pretrained", action="store_true",
                   help="evaluate the policy shipped with bevnav (bevnav/pretrained/) instead of a CHECKPOINT")
    p.add_argument("--scripted", action="store_true",
                   help="evaluate the scripted goal-seeker (turns to the goal, ignores obstacles): a floor for SR "
                        "(the same as --planner goal-seeker)")

    p.add_argument("--planner", default=None, choices=sorted(planners()),
                   help="evaluate a planner that needs no training: dwa, a Dynamic Window Approach local planner on "
                        "the same cloud and action limits (the classical baseline; bevnav/deploy/dwa.py), or the "
                        "goal-seeker")

    # the task's flags, from bevnav.task.EnvSpec; the sensor and the past clouds are the policy's own
    add_spec_arguments(p, ("world", "pedestrians", "max_steps", "collision", "subgoals"),
                       defaults={"world": "the policy's training world",
                                 "collision": "the policy's training model; footprint for --benchmark barn",
                                 "subgoals": "the policy's training setting, 0 without",
                                 "max_steps": "500; with --benchmark: 1000 for barn (its 100 s), 500 for proc:FAMILY"})
    p.add_argument("--episodes", type=int, default=100, help="episodes (default 100, as the paper)")
    p.add_argument("--seed", type=int, default=0, help="seed of the episode set (default 0)")
    p.add_argument("--num-envs", type=int, default=10, help="parallel envs; part of the episode set's definition")
    p.add_argument("--stochastic", action="store_true", help="sample actions instead of the mean action")
    p.add_argument("--json", default=None, help="write metrics and per-episode results here")
    p.add_argument("--plot", default=None, help="top-down PNG of all trajectories, coloured by outcome")
    p.add_argument("--video", default=None, help="MP4/GIF of the set's first episode (top-down + cloud)")
    p.add_argument("--device", default="cpu")
    from bevnav.worldsets import BENCHMARKS

    p.add_argument("--benchmark", default=None, choices=BENCHMARKS,
                   help="one episode in each world of a set: barn (BARN's worlds of --worlds, the challenge's start, "
                        "goal and 100 s; with the BARN score) or proc:FAMILY (held-out procedural worlds: --worlds "
                        "0-99 are proc:FAMILY:1000000..1000099); SR, collision and timeout rates (bevnav/worldsets.py)")
    p.add_argument("--worlds", default=None,
                   help="world ids for --benchmark (default: 0-199 for barn, 0-99 for proc:FAMILY), e.g. 0-49")


def run(args: argparse.Namespace) -> int:
    from bevnav.evaluate import SCRIPTED, evaluate_policy, open_any_policy

    require_positive(args, "episodes", "num_envs", "max_steps")
    output_paths(json=args.json, plot=args.plot, video=args.video)
    if sum([args.checkpoint is not None, args.pretrained, args.scripted, args.planner is not None]) != 1:
        raise UserError("give exactly one of CHECKPOINT, --pretrained, --scripted and --planner")
    checkpoint = SCRIPTED if args.scripted else args.planner or args.checkpoint
    if args.pretrained:
        checkpoint = pretrained_path()
    if args.benchmark:
        return run_benchmark(checkpoint, args)
    frames = [] if args.video else None  # episode 0 as it is evaluated
    policy = open_any_policy(checkpoint, device=args.device, world=args.world or "square")
    spec = policy.env.for_evaluation(**given_spec_fields(args))
    report, eps = evaluate_policy(policy, spec, episodes=args.episodes, seed=args.seed, num_envs=args.num_envs,
                                  deterministic=not args.stochastic, device=args.device, progress=True, frames=frames)
    print(json.dumps({k: v for k, v in report.items() if k != "episodes"}, indent=2))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.json}")
    world = report["world"]
    if args.plot:
        plot_trajectories(eps, world, args.plot, title=f"{policy.method} in {pathlib.Path(world).stem}, "
                                                        f"{spec.pedestrians} pedestrians: SR {report['metrics']['sr']:.2f}")
        print(f"wrote {args.plot}")
    if args.video:
        import imageio.v2 as imageio

        imageio.mimsave(args.video, frames, **({"fps": 10} if str(args.video).endswith((".mp4", ".gif")) else {}))
        print(f"wrote {args.video} (episode 0: {len(frames) - 1} steps)")
    return 0


def run_benchmark(checkpoint, args: argparse.Namespace) -> int:
    """``--benchmark``: the summary on stdout, the whole report in ``--json``."""
    from bevnav.worldsets import evaluate_worlds, parse_ids, parse_worlds

    if args.plot or args.video or args.world:
        raise UserError(f"--benchmark {args.benchmark} plays its own worlds (--worlds) and writes no --plot or --video")
    barn = args.benchmark == "barn"
    spec = args.worlds or ("0-199" if barn else "0-99")
    ids = parse_worlds(spec) if barn else parse_ids(spec)
    report = evaluate_worlds(checkpoint, args.benchmark, ids, collision=args.collision or "footprint",
                             device=args.device, progress=True, subgoals=args.subgoals,
                             deterministic=not args.stochastic, max_steps=args.max_steps)
    print(json.dumps({k: v for k, v in report.items() if k != "per_world"}, indent=2))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0
