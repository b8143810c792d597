"""Learning speed: how many minutes of this machine until a policy drives to its goals.

Each (method, recipe) case trains one run per seed for a wall-clock budget (``--budget``
minutes of training; the evaluations' own time is excluded and reported), in Square-World.
Every ``--mark`` minutes of training the deterministic policy plays a fixed 100-episode
*validation* set (episode seed ``--val-seed``, 1: neither Table 1's test set, seed 0, nor the
training runs' own evaluation set, seed 10000), disc collisions. Per run the JSON reports:

* ``minutes_to_threshold`` / ``steps_to_threshold``: training minutes and env steps at the first
  mark whose validation SR is >= ``--threshold`` (0.8), ``null`` when none is;
* ``test``: the policy at the end of the budget on Table 1's test set (100 episodes, seed 0,
  10 envs, 500 steps: ``bevnav reproduce``'s protocol), SR with its Wilson interval, and
  ``test_selected``: the policy of the best validation mark on the same set (the selection
  protocol: highest validation SR, the later mark on ties);
* ``env_steps_per_s`` and ``updates_per_s`` over the run's training seconds.

Per case: the median over seeds of the minutes to the threshold (a seed that never reaches it
counts as longer than the budget, so the median is ``null`` when half of them never do) and
the mean test SR. A PNG shows validation SR against training minutes and against env steps.
Runs live under ``--out`` (one directory each); a run already finished there is read, not
trained again, and a part-done one resumes, so an interrupted benchmark continues.

Run: ``bevnav bench learning --json benchmarks/results/learning.json --plot docs/learning_speed.png``
(6 cases x 3 seeds x 30 minutes and their evaluations: about 10 h); ``--quick`` for a smoke run of a
minute or two.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import pathlib
import statistics
import sys

from bevnav.analysis.figures import save_png
from bevnav.analysis.stats import mcnemar_exact
from bevnav.atomic import atomic_write_text
from bevnav.cli import field_as_flag
from bevnav.errors import BevnavError
from bevnav.machine import loadavg, machine_info

#: the default recipe beside the one the long runs and ``bevnav reproduce`` trained with
DEFAULT_CASES = ("bevnav:long", "drq-b:long", "bevnav:tuned", "drq-b:tuned")
TEST_SET = {"episodes": 100, "seed": 0, "num_envs": 10, "max_steps": 500}  # Table 1's (bevnav reproduce)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cases", nargs="+", default=list(DEFAULT_CASES), metavar="METHOD:RECIPE",
                        help=f"(method, recipe) pairs to train (default: {' '.join(DEFAULT_CASES)})")
    parser.add_argument("--seeds", nargs="+", type=int, default=[100, 101, 102],
                        help="training seeds (default 100 101 102: fresh ones, not the development runs' 0)")
    parser.add_argument("--budget", type=float, default=None,
                        help="training minutes per run (default 30; 0.5 with --quick); a finished run with a shorter "
                             "budget is continued to this one")
    parser.add_argument("--mark", type=float, default=5.0, help="training minutes between validations (default 5)")
    parser.add_argument("--threshold", type=float, default=0.8, help="validation SR to reach (default 0.8)")
    parser.add_argument("--val-seed", type=int, default=1, help="episode seed of the validation set (default 1)")
    parser.add_argument("--val-episodes", type=int, default=100, help="validation episodes per mark (default 100)")
    parser.add_argument("--test-episodes", type=int, default=TEST_SET["episodes"],
                        help="episodes of Table 1's test set (seed 0) at the end (default 100)")
    parser.add_argument("--test-at", nargs="+", type=float, default=[], metavar="MINUTES",
                        help="also play the test set with the policy of the last mark at or before each of these "
                             "training minutes, paired with the final one (e.g. 60 for a 120-minute budget: "
                             "did the second hour help?)")
    parser.add_argument("--out", default="runs/bench-learning", help="where the runs live (default runs/bench-learning)")
    parser.add_argument("--preset", default="cpu", help="network sizes (default cpu)")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or auto (default cpu)")
    parser.add_argument("--threads", type=int, default=0, help="torch threads per run (default 0: all cores)")
    parser.add_argument("--plot", metavar="PNG", default=None, help="write the SR curves here")
    parser.add_argument("--quick", action="store_true",
                        help="a smoke run: 0.5-minute budget, marks every 0.25 min, 10 episodes, tiny networks")


def parse_case(text: str) -> tuple[str, str]:
    """``"bevnav:fast"`` -> ``("bevnav", "fast")``; a bad method or recipe is a one-line error."""
    from bevnav.rl.methods import METHODS
    from bevnav.runs import RECIPES

    method, _, recipe = text.partition(":")
    if method not in METHODS:
        raise BevnavError(f"--cases {text}: unknown method {method!r} (choose from {', '.join(METHODS)})")
    recipe = recipe or "fast"
    if recipe not in RECIPES:
        raise BevnavError(f"--cases {text}: unknown recipe {recipe!r} (choose from {', '.join(RECIPES)})")
    return method, recipe


def run_config(method: str, recipe: str, seed: int, args: argparse.Namespace):
    """The TrainConfig of one benchmark run: the recipe, a wall-clock budget, validation marks."""
    from bevnav.runs import recipe_config

    sac = {"hidden_dim": 32, "batch_size": 16} if args.quick else {}
    return recipe_config(method, recipe, args.preset, sac_overrides=sac, world="square", seed=seed,
                         out=str(pathlib.Path(args.out) / f"{method}-{recipe}-s{seed}"), steps=10**9,
                         device=args.device, threads=args.threads, time_budget_s=60.0 * args.budget,
                         eval_every_s=60.0 * args.mark, eval_every=10**9, eval_seed=args.val_seed,
                         eval_episodes=args.val_episodes, checkpoint_every=25_000, save_buffer=not args.quick,
                         keep_policies=True, **({"warmup": 200, "buffer_size": 5000} if args.quick else {}))


def train_run(cfg) -> None:
    """Train ``cfg`` to its budget: a new run, a resumed part-done one (Ctrl-C, ``kill``), one
    finished with a shorter budget continued from its last checkpoint, or nothing if finished."""
    from bevnav.train import train

    out = pathlib.Path(cfg.out)
    done = out / "done.json"
    if done.exists():
        if json.loads(done.read_text()).get("train_s", 0.0) >= cfg.time_budget_s - 1.0:
            return
        done.unlink()  # a longer budget than it finished: go on from its final checkpoint
    with contextlib.redirect_stdout(sys.stderr):  # the run's own lines; stdout is the JSON
        train(cfg, resume=(out / "checkpoint.pt").exists(), progress=sys.stderr.isatty())


def read_marks(out: pathlib.Path) -> list[dict]:
    """The run's validation marks from its eval.csv: step, train_s, eval_s, sr, and the rest."""
    with (out / "eval.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    num = lambda v: float(v) if v not in ("", None) else None
    return [{k: (int(float(v)) if k == "step" else num(v)) for k, v in r.items()} for r in rows]


def first_reaching(marks: list[dict], threshold: float) -> dict | None:
    """The first mark whose SR is >= ``threshold`` (None if none)."""
    return next((m for m in marks if m["sr"] >= threshold), None)


def selected_mark(marks: list[dict]) -> dict:
    """The mark the validation set selects: the highest SR, the later one on ties."""
    return max(reversed(marks), key=lambda m: m["sr"])


def test_sr(out: pathlib.Path, step: int, policy: pathlib.Path, args: argparse.Namespace) -> dict:
    """The run's policy of env step ``step`` (file ``policy``) on Table 1's test set (disc): SR,
    its Wilson interval, collision and timeout rates.

    Kept in ``OUT/test_sets.json`` (keyed by step, episodes and device), so a later benchmark
    that reads the finished run (e.g. one JSON for runs trained in two processes) does not play
    the set again; the evaluation is deterministic.
    """
    cache, key = out / "test_sets.json", f"{step}:{args.test_episodes}:{args.device}"
    known = json.loads(cache.read_text()) if cache.exists() else {}
    if "outcomes" not in known.get(key, {}):  # (entries before 2026-12-25 lack the episodes' outcomes)
        known[key] = _play_test_set(policy, args)
        atomic_write_text(cache, json.dumps(known, indent=1) + "\n")
    return known[key]


def _play_test_set(policy: pathlib.Path, args: argparse.Namespace) -> dict:
    from bevnav.evaluate import evaluate_policy
    from bevnav.runs import open_policy

    trained = open_policy(policy, device=args.device)
    spec = trained.env.for_evaluation(world="square", max_steps=TEST_SET["max_steps"], collision="disc")
    report, _ = evaluate_policy(trained, spec, episodes=args.test_episodes, seed=TEST_SET["seed"],
                                num_envs=min(TEST_SET["num_envs"], args.test_episodes), device=args.device)
    m = report["metrics"]
    return {"policy_step": report["policy_step"], "sr": m["sr"], "sr_ci95": m["sr_ci"],
            "collision_rate": m["collision_rate"], "timeout_rate": m["timeout_rate"],
            "outcomes": "".join(OUTCOME[_ending(e)] for e in report["episodes"])}


#: an episode's ending as one letter of a test entry's ``outcomes`` (episode order)
OUTCOME = {"success": "S", "collision": "C", "timeout": "T"}


def _ending(episode: dict) -> str:
    return next((k for k in ("success", "collision") if episode[k]), "timeout")


def paired(final: dict, earlier: dict) -> dict:
    """The final policy against an earlier one on the same test episodes: the SR difference,
    the episodes only one of them reached, and the exact McNemar p-value."""
    a, b = final["outcomes"], earlier["outcomes"]
    final_only = sum(x == "S" and y != "S" for x, y in zip(a, b))
    earlier_only = sum(y == "S" and x != "S" for x, y in zip(a, b))
    return {"sr_difference": round(final["sr"] - earlier["sr"], 4), "final_only": final_only,
            "earlier_only": earlier_only, "mcnemar_p": round(mcnemar_exact(final_only, earlier_only), 4)}


def mark_at(marks: list[dict], minutes: float) -> dict | None:
    """The last mark at or before ``minutes`` of training (None if the first came later)."""
    return next((m for m in reversed(marks) if m["train_s"] <= 60.0 * minutes + 1.0), None)


def run_row(method: str, recipe: str, seed: int, cfg, args: argparse.Namespace) -> dict:
    """One finished run's figures (reads its logs and evaluates its policies on the test set)."""
    from bevnav.runs import policy_snapshot_path

    out = pathlib.Path(cfg.out)
    marks = read_marks(out)
    done = json.loads((out / "done.json").read_text())
    train_s = done.get("train_s") or marks[-1]["train_s"]
    hit = first_reaching(marks, args.threshold)
    pick = selected_mark(marks)
    test = test_sr(out, done["step"], out / "policy.pt", args)
    # the selected policy is often the final one: its test set is then played once
    selected = (test if pick["step"] == done["step"]
                else test_sr(out, pick["step"], policy_snapshot_path(out, pick["step"]), args))
    earlier = []
    for minutes in getattr(args, "test_at", []):
        if (m := mark_at(marks, minutes)) is not None and m["step"] != done["step"]:
            t = test_sr(out, m["step"], policy_snapshot_path(out, m["step"]), args)
            earlier.append({"minutes": minutes, "mark_minutes": round(m["train_s"] / 60, 2), "step": m["step"],
                            "test": t, "final_vs_this": paired(test, t)})
    return {
        "method": method, "recipe": recipe, "seed": seed, "run": str(out),
        "minutes_to_threshold": round(hit["train_s"] / 60, 2) if hit else None,
        "steps_to_threshold": hit["step"] if hit else None,
        "train_minutes": round(train_s / 60, 2), "env_steps": done["step"], "updates": done["updates"],
        "env_steps_per_s": round(done["step"] / train_s, 1), "updates_per_s": round(done["updates"] / train_s, 2),
        "eval_s_total": round(sum(m["eval_s"] or 0.0 for m in marks), 1),
        "marks": [{"minutes": round(m["train_s"] / 60, 2), "step": m["step"], "val_sr": m["sr"],
                   "eval_s": m["eval_s"]} for m in marks],
        "test": test, "selected_step": pick["step"], "test_selected": selected,
        **({"test_at": earlier} if earlier else {}),
    }


def case_summary(rows: list[dict], budget_min: float) -> dict:
    """Median minutes to the threshold over seeds (never = past the budget) and mean test SR."""
    times = [r["minutes_to_threshold"] if r["minutes_to_threshold"] is not None else math.inf for r in rows]
    med = statistics.median(times)
    mean = lambda xs: round(statistics.fmean(xs), 3)
    return {"method": rows[0]["method"], "recipe": rows[0]["recipe"], "seeds": [r["seed"] for r in rows],
            "median_minutes_to_threshold": round(med, 2) if math.isfinite(med) else None,
            "reached": f"{sum(math.isfinite(t) for t in times)}/{len(rows)} within {budget_min:g} min",
            "mean_test_sr": mean([r["test"]["sr"] for r in rows]),
            "mean_test_sr_selected": mean([r["test_selected"]["sr"] for r in rows]),
            "median_env_steps_per_s": statistics.median(r["env_steps_per_s"] for r in rows),
            "median_updates_per_s": statistics.median(r["updates_per_s"] for r in rows),
            **_at_summary(rows)}


def _at_summary(rows: list[dict]) -> dict:
    """Per ``--test-at`` minute: the mean test SR over the seeds that have it, and the mean of
    (final - then)."""
    at: dict[str, list[dict]] = {}
    for r in rows:
        for t in r.get("test_at", []):
            at.setdefault(f"{t['minutes']:g}", []).append(t)
    if not at:
        return {}
    mean = lambda xs: round(statistics.fmean(xs), 3)
    return {"mean_test_sr_at": {k: mean([t["test"]["sr"] for t in ts]) for k, ts in at.items()},
            "mean_final_minus_at": {k: mean([t["final_vs_this"]["sr_difference"] for t in ts]) for k, ts in at.items()}}


def plot(rows: list[dict], threshold: float, path: str, events: list[tuple[float, str]] = ()) -> None:
    """Validation SR against training minutes (left) and env steps (right), one line a run;
    ``events`` (minutes, label) are marked on the left."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys((r["method"], r["recipe"]) for r in rows))
    colours = {c: plt.cm.tab10(i % 10) for i, c in enumerate(cases)}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for r in rows:
        c = (r["method"], r["recipe"])
        xs = ([m["minutes"] for m in r["marks"]], [m["step"] for m in r["marks"]])
        ys = [m["val_sr"] for m in r["marks"]]
        label = f"{c[0]} ({c[1]})" if r["seed"] == min(q["seed"] for q in rows if (q["method"], q["recipe"]) == c) else None
        for ax, x in zip(axes, xs):
            ax.plot(x, ys, "o-", color=colours[c], label=label, alpha=0.8, ms=3)
    for ax, xl in zip(axes, ("training minutes (evaluations excluded)", "env steps")):
        ax.axhline(threshold, color="grey", ls="--", lw=0.8)
        ax.set_xlabel(xl)
        ax.grid(alpha=0.3)
    for minutes, label in events:
        axes[0].axvline(minutes, color="k", lw=0.8, ls=":")
        axes[0].text(minutes, 0.02, f" {label}", fontsize=8, rotation=90, va="bottom")
    axes[0].set_ylabel("validation SR (100 episodes, Square-World, disc)")
    axes[0].set_ylim(0, 1)
    axes[0].legend(fontsize=8, loc="lower right")
    fig.suptitle("Learning speed on this machine (one line per seed)")
    fig.tight_layout()
    pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
    save_png(fig, path, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> dict:
    import numba

    if args.quick:
        args.mark, args.val_episodes, args.test_episodes = 0.25, 10, 10
    if args.budget is None:
        args.budget = 0.5 if args.quick else 30.0
    cases = [parse_case(c) for c in args.cases]
    try:  # every config first: a bad value is a one-line error before hours of training
        configs = [(m, r, s, run_config(m, r, s, args)) for m, r in cases for s in args.seeds]
    except BevnavError as exc:
        raise field_as_flag(exc, args) from None
    load = loadavg()
    rows = []

    def result(complete: bool) -> dict:
        cases_done = [c for c in cases if any((r["method"], r["recipe"]) == c for r in rows)]
        return {
            "benchmark": "learning", "complete": complete,
            "machine": machine_info(torch_threads=args.threads or None, numba_threads=numba.get_num_threads(),
                                    loadavg_1min_before_after=[load, loadavg()]),
            "settings": {"world": "square", "collision": "disc", "budget_minutes": args.budget,
                         "mark_minutes": args.mark, "threshold": args.threshold,
                         "validation_set": {"episodes": args.val_episodes, "seed": args.val_seed},
                         "test_set": {**TEST_SET, "episodes": args.test_episodes},
                         "selection": "test_selected: the mark with the highest validation SR (the later on ties)",
                         "preset": args.preset, "device": args.device, "quick": args.quick},
            "cases": [case_summary([r for r in rows if (r["method"], r["recipe"]) == c], args.budget)
                      for c in cases_done],
            "runs": rows,
        }

    for method, recipe, seed, cfg in configs:
        print(f"bench learning: {method} ({recipe}) seed {seed}: training {args.budget:g} min in {cfg.out}",
              file=sys.stderr, flush=True)
        train_run(cfg)
        rows.append(run_row(method, recipe, seed, cfg, args))
        r = rows[-1]
        print(f"bench learning: {method} ({recipe}) seed {seed}: SR >= {args.threshold} after "
              f"{r['minutes_to_threshold']} min ({r['steps_to_threshold']} steps); test SR {r['test']['sr']:.2f} "
              f"(selected {r['test_selected']['sr']:.2f}); {r['env_steps_per_s']} env steps/s",
              file=sys.stderr, flush=True)
        if args.plot:
            plot(rows, args.threshold, args.plot)
        if getattr(args, "json", "-") not in ("-", None) and len(rows) < len(configs):
            write_json(result(False), args.json)  # what is done so far survives an interruption
    return result(True)


def write_json(result: dict, path: str) -> None:
    pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(pathlib.Path(path), json.dumps(result, indent=2) + "\n")
