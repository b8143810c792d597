"""What is done already: a run directory's state (new, part done, done; trained with the asked
configuration or not) and whether a stored evaluation report can stand for the one asked for
(same episode set, same code where that is asked)."""

from __future__ import annotations

import json
import os
import pathlib

from bevnav.errors import BevnavError
from bevnav.machine import eval_code, eval_code_at
from bevnav.reproduce.config import ReproduceConfig


def _comparable(d: dict) -> dict:
    """A config dict without the fields that may change between invocations of one run."""
    d = {**d.get("env", {}), **d}  # the task's fields beside the loop's, so a difference names its field
    d = {k: v for k, v in d.items() if k not in ("env", "out", "steps", "device", "threads")}
    return json.loads(json.dumps(d))  # tuples -> lists, as read back from TOML / JSON


def check_run_dir(cfg) -> str:
    """``"done"``, ``"resume"`` (a checkpoint exists) or ``"new"`` for the run at ``cfg.out``.

    A run directory trained with another configuration raises :class:`BevnavError` (a
    different method or K must not be mixed into a table)."""
    from bevnav.runs import read_config

    out = pathlib.Path(cfg.out)
    if not (out / "config.toml").exists():
        return "new"
    old = read_config(out)
    a, b = _comparable(old.to_dict()), _comparable(cfg.to_dict())
    if a != b:
        key = next(k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k))
        raise BevnavError(f"{out}: trained with {key} = {a.get(key)!r}, this reproduce asks for {b.get(key)!r} "
                          "(use another --out or remove the run)")
    done = out / "done.json"
    if done.exists() and json.loads(done.read_text()).get("step", -1) >= cfg.steps:
        return "done"
    return "resume" if (out / "checkpoint.pt").exists() else "new"


def eval_paths(run_dir: pathlib.Path, world: str, pedestrians: int,
               collision: str = "disc") -> tuple[pathlib.Path, pathlib.Path]:
    """``eval/<world>-p<N>.json`` and its ``.png`` (``-footprint`` before the suffix for that
    collision model, so evaluations under both models sit side by side)."""
    stem = f"{world}-p{pedestrians}" + ("" if collision == "disc" else f"-{collision}")
    return run_dir / "eval" / f"{stem}.json", run_dir / "eval" / f"{stem}.png"


def eval_done(run_dir: pathlib.Path, world: str, pedestrians: int, rc: ReproduceConfig) -> bool:
    """True when the evaluation's JSON exists for the run's final policy and this episode set
    (with ``rc.same_code``: and was written by this code version, :func:`same_code`)."""
    path, _ = eval_paths(run_dir, world, pedestrians, rc.collision)
    done = run_dir / "done.json"
    if not (path.exists() and done.exists()):
        return False
    try:
        r = json.loads(path.read_text())
    except json.JSONDecodeError:
        return False
    return r.get("policy_step") == json.loads(done.read_text()).get("step") and reusable(r, rc)


def reusable(report: dict, rc: ReproduceConfig) -> bool:
    """Whether an evaluation report can stand for ``rc``'s: played on its episode set
    (:func:`same_episode_set`) and, with ``rc.same_code``, written by this code (:func:`same_code`)."""
    return same_episode_set(report, rc) and (not rc.same_code or same_code(report))


def eval_spec(policy, world: str, pedestrians: int, rc: "ReproduceConfig"):
    """The task of one of the tables' evaluations: ``policy``'s (sensor, past clouds) in ``world``
    with ``pedestrians``, the protocol's episode limit and collision model."""
    return policy.env.for_evaluation(world=world, pedestrians=pedestrians, max_steps=rc.eval_max_steps,
                                     collision=rc.collision)


def report_eval_code(report: dict) -> str | None:
    """The evaluation code (:func:`bevnav.machine.eval_code`) that wrote an evaluation report: its
    ``eval_code``, or for a report from before they carried one, that of the commit its ``code``
    names (None: not recorded, uncommitted changes, or a commit this checkout lacks)."""
    if report.get("eval_code"):
        return report["eval_code"]
    commit = report_commit(report)
    return None if commit is None or commit.endswith("+dirty") else eval_code_at(commit)


def report_commit(report: dict) -> str | None:
    """The commit an evaluation report's ``code`` names (``"bevnav 0.1.0 git <commit>[+dirty]"``), or None."""
    code = report.get("code") or ""
    return code.split(" git ", 1)[1] if " git " in code else None


def same_code(report: dict) -> bool:
    """Whether this copy's evaluation code wrote an evaluation report (:func:`report_eval_code`,
    and the same torch where the report names one).

    The same policy and episodes give the same report for one evaluation code, but a change that
    only moves float rounding in an encoder flips a few episodes (docs/experiments.md, "How far
    float rounding moves an evaluation"); re-evaluating every run with one code (``--same-code``)
    gives a table one rounding. Commits that touch none of :data:`bevnav.machine.EVAL_CODE`
    (reports, docs, commands) keep their evaluations. A report from before reports named their
    code never matches."""
    import torch

    return report_eval_code(report) == eval_code() and report.get("torch", torch.__version__) == torch.__version__


def same_episode_set(report: dict, rc: ReproduceConfig) -> bool:
    """Whether an evaluation report was played on ``rc``'s fixed episode set (by this code's
    definition of one: :data:`~bevnav.evaluate.EPISODE_SET_VERSION`)."""
    from bevnav.evaluate import EPISODE_SET_VERSION

    return (report.get("num_episodes"), report.get("episodes_seed"), report.get("num_envs"),
            report.get("max_steps"), report.get("episode_set_version"), report.get("collision_model", "disc")) == (
        rc.episodes, rc.episode_seed, rc.eval_envs, rc.eval_max_steps, EPISODE_SET_VERSION, rc.collision)


def logged_step(run_dir: pathlib.Path) -> int | None:
    """The last env step a run wrote to its ``losses.csv``; None before its first row."""
    try:
        with (run_dir / "losses.csv").open("rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            last = f.read().decode(errors="replace").strip().splitlines()[-1]
        return int(float(last.split(",")[0]))
    except (OSError, ValueError, IndexError):  # no file yet, or only the header
        return None
