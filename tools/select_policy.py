"""Pick a run's best kept policy on a validation episode set, then score it on the test set.

Training evaluations (20 episodes, episode seed 10000) move by +-0.2, so the step they like
best is partly luck, and choosing among policies on the set you report inflates the number.
This does the selection honestly: every policy kept under ``RUN/policies/`` (from ``--from``
on) is evaluated on a *validation* set (``--val-seed``, default 1), the best by SR (then SPL)
is chosen, and only that one is scored on the *test* set (episode seed 0, the set of
``bevnav eval`` and the README tables). Square-World, no pedestrians, deterministic.

    python tools/select_policy.py runs/bevnav-flat-square-s0 --from 120000 \\
        --json docs/results/interim/select-bevnav.json

About a minute per 100-episode evaluation on one core with the cpu preset.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys


def _summary(report: dict) -> dict:
    m = report["metrics"]
    return {"step": report["policy_step"], "sr": m["sr"], "sr_ci": m["sr_ci"], "spl": m["spl"],
            "collision_rate": m["collision_rate"], "timeout_rate": m["timeout_rate"], "reward": m["reward"]}


def _task(path, args) -> tuple:
    """The policy at ``path`` and the task both sets pose it (``--world``, ``--collision``)."""
    from bevnav.runs import open_policy

    policy = open_policy(path)
    changes = {"world": args.world, **({"collision": args.collision} if args.collision else {})}
    return policy, policy.env.for_evaluation(**changes)


def main() -> None:
    from bevnav.evaluate import evaluate_policy
    from bevnav.robot.body import COLLISION_MODELS
    from bevnav.runs import kept_policies

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", help="run directory with a policies/ folder")
    ap.add_argument("--from", dest="start", type=int, default=0, help="only policies kept at this env step or later")
    ap.add_argument("--world", default="square")
    ap.add_argument("--episodes", type=int, default=100, help="episodes per evaluation, both sets (default 100)")
    ap.add_argument("--val-seed", type=int, default=1,
                    help="episode seed of the validation set (default 1; 0 is the test set)")
    ap.add_argument("--collision", default=None, choices=list(COLLISION_MODELS),
                    help="collision model of both sets (default: the run's own)")
    ap.add_argument("--json", default=None, help="write every validation result and the test result here")
    args = ap.parse_args()
    if args.val_seed == 0:
        raise SystemExit("select_policy: --val-seed 0 is the test set; choose another")
    run = pathlib.Path(args.run)
    candidates = [(s, path) for s, path in kept_policies(run) if s >= args.start]
    if not candidates:
        raise SystemExit(f"select_policy: no kept policies in {run / 'policies'} from step {args.start}")
    validation = []
    for step, path in candidates:
        report = evaluate_policy(*_task(path, args), episodes=args.episodes, seed=args.val_seed)[0]
        validation.append(dict(_summary(report), checkpoint=str(path)))
        print(f"select_policy: step {step}: validation SR {validation[-1]['sr']:.2f}, SPL {validation[-1]['spl']:.2f}",
              file=sys.stderr, flush=True)
    best = max(validation, key=lambda v: (v["sr"], v["spl"]))
    test = _summary(evaluate_policy(*_task(best["checkpoint"], args), episodes=args.episodes, seed=0)[0])
    out = {"run": str(run), "world": args.world, "episodes": args.episodes, "validation_seed": args.val_seed,
           "collision": args.collision or "the run's own",
           "test_seed": 0, "validation": validation, "chosen": best["checkpoint"], "test": test}
    print(json.dumps({"chosen": best["checkpoint"], "validation_sr": best["sr"], "test": test}))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    from bevnav.cli import run_tool

    sys.exit(run_tool(main))
