"""Copy the small artifacts of training runs into the repo (so a later session, on a new
machine, can look at them and resume) and plot their learning curves.

    python tools/snapshot_runs.py runs/bevnav-square-s0 runs/sac-b-square-s0 --curves docs/curves_square.png \\
        --pretrained best

Copies config.toml, the CSV logs (machines.csv: the machine of each start), checkpoint.pt, policy.pt and, for `bevnav reproduce` runs,
done.json and eval/ (not the replay buffer, which is hundreds of MB) to artifacts/runs/<name>/;
a finished run (done.json) goes without its checkpoint (12 MB, only needed to extend it) unless
``--with-checkpoint``, and the checkpoint an earlier snapshot left in ``--dest`` is removed
(``--dest artifacts/runs/reproduce`` for reproduce runs: ``cp -r artifacts/runs/reproduce runs/``
and the same ``bevnav reproduce`` command then resumes them). A run may be snapshotted while it
trains: its latest periodic checkpoint (every ``checkpoint_every`` = 5k steps) is copied first and
the copied logs are cut to that step, so the snapshot is one consistent state to resume from. Resume with
``cp -r artifacts/runs/<name> runs/ && bevnav train --resume runs/<name>``: the replay buffer
refills from the resumed policy. ``--pretrained RUN`` also makes RUN's policy the one shipped
in the package (``bevnav/pretrained/``, what ``bevnav eval --pretrained`` runs), with a card
saying which run, at which step, its training evaluation there and a 100-episode evaluation;
``--pretrained RUN@STEP`` ships the policy kept at that step (``RUN/policies/``), e.g. the one
``tools/select_policy.py`` chose.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import sys

# checkpoint.pt first: a run that is still training writes a new one every few thousand steps,
# and its logs, copied after it, then reach at least its step (the rows past it are cut below)
FILES = ("checkpoint.pt", "config.toml", "eval.csv", "train.csv", "losses.csv", "policy.pt", "done.json",
         "machines.csv")
LOGS = ("train.csv", "eval.csv", "losses.csv")  # step-first logs: a resume drops their rows past the checkpoint
DIRS = ("eval",)  # bevnav reproduce's evaluations of the run: their JSONs (the PNGs are in docs/results)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--dest", default="artifacts/runs")
    ap.add_argument("--with-checkpoint", action="store_true",
                    help="keep checkpoint.pt of finished runs too (done.json; default: only of unfinished ones)")
    ap.add_argument("--curves", default=None, help="also write learning curves here (PNG)")
    ap.add_argument("--pretrained", default=None, metavar="RUN",
                    help="ship RUN's policy.pt as the pretrained policy (RUN@STEP: the one kept at STEP); "
                         "'best': the run whose last evaluation has the highest SR")
    ap.add_argument("--pretrained-episodes", type=int, default=100,
                    help="evaluate the shipped policy on this many episodes (seed 0) for its card (0: skip)")
    args = ap.parse_args()
    for run in map(pathlib.Path, args.runs):
        dst = pathlib.Path(args.dest) / run.name
        dst.mkdir(parents=True, exist_ok=True)
        done = (run / "done.json").exists() and not args.with_checkpoint
        for f in FILES:
            if (run / f).exists() and not (done and f == "checkpoint.pt"):
                shutil.copy2(run / f, dst / f)
        if done and (dst / "checkpoint.pt").exists():  # an earlier snapshot's, from before the run finished
            (dst / "checkpoint.pt").unlink()
            print(f"{dst / 'checkpoint.pt'}: removed (the run is finished)")
        for d in DIRS:
            for f in sorted((run / d).glob("*.json")):
                (dst / d).mkdir(exist_ok=True)
                shutil.copy2(f, dst / d / f.name)
        training = not (run / "done.json").exists() and (run / "checkpoint.pt").exists()
        cut = cut_logs_to_checkpoint(dst) if training else ""
        print(f"{run} -> {dst}{cut}")
    if args.curves:
        from bevnav.report import plot_curves

        print("wrote", plot_curves(args.runs, args.curves, title="Square-World, cpu preset, seed 0"))
    if args.pretrained:
        ship_pretrained(str(best_run(args.runs)) if args.pretrained == "best" else args.pretrained,
                        args.pretrained_episodes)
    print(run_table(map(pathlib.Path, args.runs)))
    size = sum(f.stat().st_size for f in pathlib.Path(args.dest).rglob("*") if f.is_file())
    print(f"{args.dest}: {size / 1e6:.1f} MB" + (" (the device tool sends at most 64 MiB of working tree: "
                                                  "tools/device_check.sh says how to leave artifacts/ out)"
                                                  if size > 45e6 else ""))


def cut_logs_to_checkpoint(dst: pathlib.Path) -> str:
    """Cut the copied logs of an unfinished run to its copied checkpoint's step, as a resume from
    that checkpoint would (a run snapshotted while it trains has logged past its last checkpoint);
    returns a note for the output line."""
    from bevnav.train import drop_rows_after
    from bevnav.runs import CheckpointError, load_checkpoint

    try:
        step = int(load_checkpoint(dst / "checkpoint.pt")["step"])
    except CheckpointError as exc:
        sys.exit(f"snapshot_runs: error: {exc}")
    dropped = sum(drop_rows_after(dst / f, step) for f in LOGS)
    return f" (checkpoint at step {step}" + (f"; {dropped} log rows after it left out)" if dropped else ")")


def run_table(runs) -> str:
    """The README's table of the long runs: steps so far and every evaluation's SR."""
    from bevnav.report import read_csv

    lines = ["| run | env steps so far | evaluation SR (20 episodes) at 10k, 20k, ... | last evaluation: SR, SPL, "
             "reward, collisions |", "| --- | ---: | --- | --- |"]
    for run in runs:
        ev, lo = read_csv(run / "eval.csv"), read_csv(run / "losses.csv")
        steps = int(lo["step"][-1]) if lo else 0
        if not ev:
            lines.append(f"| {run.name} | {steps} | – | – |")
            continue
        srs = ", ".join(f"{v:.2f}" for v in ev["sr"])
        last = (f"step {int(ev['step'][-1])}: SR {ev['sr'][-1]:.2f}, SPL {ev['spl'][-1]:.2f}, "
                f"reward {ev['reward'][-1]:.1f}, collisions {ev['collision_rate'][-1]:.2f}")
        lines.append(f"| {run.name} | {steps} | {srs} | {last} |")
    return "\n".join(lines)


def best_run(runs) -> pathlib.Path:
    """The run whose last evaluation has the highest SR (ties: the later step)."""
    from bevnav.report import read_csv

    def key(run):
        ev = read_csv(pathlib.Path(run) / "eval.csv")
        return (float(ev["sr"][-1]), float(ev["step"][-1])) if ev else (-1.0, 0.0)

    return pathlib.Path(max(runs, key=key))


def ship_pretrained(spec: str, episodes: int) -> None:
    """Copy RUN/policy.pt (``spec`` = RUN) or the policy kept at STEP (RUN@STEP) into
    bevnav/pretrained/ with a card.json describing it, including an evaluation of exactly that
    file (`bevnav eval --pretrained --episodes N --seed 0`)."""
    import math

    import torch

    from bevnav.evaluate import EPISODE_SET_VERSION, evaluate_policy, json_safe
    from bevnav.pretrained import CARD_FILE, POLICY_FILE
    from bevnav.report import read_csv
    from bevnav.errors import BevnavError
    from bevnav.runs import resolve_policy

    try:
        run, _, src = resolve_policy(spec)
    except BevnavError as exc:
        raise SystemExit(f"snapshot_runs: {exc}") from None
    dest = pathlib.Path(__file__).resolve().parents[1] / "bevnav" / "pretrained"
    policy = torch.load(src, map_location="cpu", weights_only=True)
    cfg = policy["config"]
    ev = read_csv(run / "eval.csv")
    rows = [i for i, s in enumerate(ev["step"]) if int(s) == int(policy["step"])] if ev else []
    at = rows[-1] if rows else -1  # the training evaluation of this policy (else the last one)
    train_eval = {k: (float(v[at]) if math.isfinite(v[at]) else None) for k, v in ev.items()} if ev else {}
    card = {"run": run.name, "method": cfg["method"], "preset": cfg["preset"], "world": cfg["world"],
            "seed": cfg["seed"], "step": int(policy["step"]), "velocity_weight": cfg["velocity_weight"],
            "progress_weight": cfg.get("progress_weight", 1.0), "pool": cfg["sac"].get("pool", "max"),
            "n_step": cfg["sac"].get("n_step", 1),
            "training_evaluation": {"note": f"{cfg['eval_episodes']} episodes, episode seed 10000, during training"
                                            + ("" if rows else " (the run's last; none at this step)"),
                                    **train_eval}}
    if episodes:  # with the collision model it trained with, and with the robot's footprint
        for key, collision in (("evaluation", None), ("evaluation_footprint", "footprint")):
            report = evaluate_policy(src, world=cfg["world"], episodes=episodes, seed=0, collision=collision)[0]
            m = report["metrics"]
            flag = f" --collision {collision}" if collision else ""
            card[key] = {"command": f"bevnav eval --pretrained --world {cfg['world']} --episodes {episodes} --seed 0"
                                    + flag,
                         "episode_set_version": EPISODE_SET_VERSION, "collision_model": report["collision_model"],
                         "code": report["code"],  # bit for bit only with this commit's float rounding
                         **{k: m[k] for k in ("sr", "sr_ci", "velocity", "spl", "reward", "collision_rate",
                                              "timeout_rate")}}
    shutil.copy2(src, dest / POLICY_FILE)
    (dest / CARD_FILE).write_text(json.dumps(json_safe(card), indent=2) + "\n")
    print(f"{src} -> {dest / POLICY_FILE} (step {card['step']})")


if __name__ == "__main__":
    from bevnav.cli import run_tool

    sys.exit(run_tool(main))
