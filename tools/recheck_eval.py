"""Re-run stored evaluations with this copy's code and say whether each episode comes out the same.

The reports of ``bevnav reproduce`` name the evaluation code that wrote each number (the
fingerprint of ``bevnav.machine.EVAL_CODE``'s files). When a table mixes versions, this asks
whether they differ here: each given evaluation JSON of a run (``RUN/eval/<world>-p<N>[-footprint].json``)
is played again on its own episode set (world, pedestrians, seed, episode count, env count, step
limit and collision model read from the JSON; the policy is the run's ``policy.pt``) and compared episode by episode on outcome, steps, return, path length
and closest approach to a pedestrian. ``--eval-only --same-code`` is the way to put a whole
table on one version; this is the quick check of a few.

    python tools/recheck_eval.py runs/reproduce/bevnav-s0/eval/lobby-p20-footprint.json \\
        runs/reproduce/sac-b-s2/eval/square-p0.json [--json out.json]

About 10-30 s per 100-episode evaluation on one core (cpu preset).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys

FIELDS = ("success", "collision", "timeout", "steps", "ret", "path_length", "min_pedestrian_distance")


def recheck(path: pathlib.Path) -> dict:
    """Play ``path``'s evaluation again with this code; counts of identical episodes."""
    from bevnav.errors import BevnavError
    from bevnav.evaluate import EPISODE_SET_VERSION, evaluate_policy
    from bevnav.machine import eval_code
    from bevnav.runs import open_policy

    try:
        old = json.loads(path.read_text())
        world, peds, episodes = old["world"], int(old["pedestrians"]), old["episodes"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise BevnavError(f"{path}: not a bevnav eval JSON ({type(exc).__name__}: {exc})") from None
    if old.get("episode_set_version") != EPISODE_SET_VERSION:
        raise BevnavError(f"{path}: episode set version {old.get('episode_set_version')}, this code draws "
                          f"version {EPISODE_SET_VERSION}: not the same episodes")
    policy = open_policy(path.parent.parent / "policy.pt")
    spec = policy.env.for_evaluation(world=world, pedestrians=peds, max_steps=old["max_steps"],
                                     collision=old.get("collision_model", "disc"))
    report, _ = evaluate_policy(policy, spec, episodes=len(episodes), seed=old["episodes_seed"],
                                num_envs=old["num_envs"])
    if report["policy_step"] != old.get("policy_step"):
        raise BevnavError(f"{path}: evaluated the policy of step {old.get('policy_step')}, the run's policy.pt "
                          f"is now step {report['policy_step']}")
    same = sum(all(a.get(k) == b.get(k) for k in FIELDS) for a, b in zip(episodes, report["episodes"]))
    return {"evaluation": str(path), "eval_code_then": old.get("eval_code"), "eval_code_now": eval_code(),
            "episodes": len(episodes), "identical": same, "sr_then": old["metrics"]["sr"],
            "sr_now": report["metrics"]["sr"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("evaluations", nargs="+", type=pathlib.Path, help="RUN/eval/*.json files")
    ap.add_argument("--json", type=pathlib.Path, default=None, help="write the results here too")
    args = ap.parse_args(argv)
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    results = []
    for path in args.evaluations:
        r = recheck(path)
        results.append(r)
        print(f"{path}: {r['identical']} of {r['episodes']} episodes identical (SR then {r['sr_then']:.2f}, "
              f"now {r['sr_now']:.2f}; eval code then {r['eval_code_then']}, now {r['eval_code_now']})")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")
    return 0 if all(r["identical"] == r["episodes"] for r in results) else 1


if __name__ == "__main__":
    from bevnav.cli import run_tool

    sys.exit(run_tool(main))
