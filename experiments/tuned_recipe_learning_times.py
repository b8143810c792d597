"""How long did the ``tuned`` recipe (the long runs, ``bevnav reproduce``) take to a policy that
reaches its goals? Read from the 27 runs' logs under artifacts/runs/reproduce.

Answered 2026-12-21 (docs/learning_speed.md, "Today's recipe"): for each run, the training
hours (from losses.csv: each 1,000-step row took 1000 / env_steps_per_s seconds, summed; two
runs shared the machine's 2 cores, 1 thread each, as the benchmark's lanes do) and env steps at
the first 20-episode training evaluation (seed 10000) with SR >= 0.8, and that evaluation's SR
at 0.5 h, 1 h and 2 h of training. A 20-episode evaluation is not the benchmark's 100-episode
validation set: read these as the optimistic side of today's figures (20 episodes reach 0.8 by
chance more often).

Run: ``python experiments/tuned_recipe_learning_times.py [METHOD ...]`` (default bevnav drq-b sac-b).
"""

import csv
import pathlib
import sys

RUNS = pathlib.Path(__file__).resolve().parents[1] / "artifacts" / "runs" / "reproduce"


def training_hours(run: pathlib.Path) -> dict[int, float]:
    """env step -> training hours at that step (the losses.csv rows' intervals summed)."""
    hours, prev, total = {}, 0, 0.0
    with (run / "losses.csv").open(newline="") as f:
        for row in csv.DictReader(f):
            step, rate = int(row["step"]), float(row["env_steps_per_s"])
            total += (step - prev) / rate / 3600
            hours[step], prev = total, step
    return hours


def at_hours(evals: list[tuple[int, float, float]], h: float):
    """SR of the last evaluation at or before ``h`` training hours."""
    before = [sr for _, hh, sr in evals if hh <= h]
    return before[-1] if before else None


def main() -> None:
    methods = sys.argv[1:] or ["bevnav", "drq-b", "sac-b"]
    print("run, hours to SR >= 0.8 (20 episodes), steps then, SR at 0.5 / 1 / 2 h")
    for method in methods:
        for run in sorted(RUNS.glob(f"{method}-s[0-9]")):
            hours = training_hours(run)
            steps = sorted(hours)
            evals = []
            with (run / "eval.csv").open(newline="") as f:
                for row in csv.DictReader(f):
                    step = int(row["step"])
                    near = min(steps, key=lambda s: abs(s - step))
                    evals.append((step, hours[near], float(row["sr"])))
            hit = next(((s, h) for s, h, sr in evals if sr >= 0.8), None)
            when = f"{hit[1]:.2f} h, {hit[0]} steps" if hit else "never (200k steps)"
            print(f"{run.name}: {when}; SR {at_hours(evals, 0.5)} / {at_hours(evals, 1)} / {at_hours(evals, 2)}")


if __name__ == "__main__":
    main()
