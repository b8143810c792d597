"""``bevnav train``: train a method in a world; ``--resume RUN`` continues a run."""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib

from bevnav.cli import (add_dataclass_arguments, add_spec_arguments, field_as_flag, given_fields,
                        given_spec_fields, option)
from bevnav.deadline import EXIT_TIME_LIMIT, interrupt_after
from bevnav.errors import BevnavError

HELP = "train a navigation policy (SAC + BEVNav or a baseline); --resume continues a run"


#: what a recipe (:data:`bevnav.runs.RECIPES`) may set, as the help says it
RECIPE_DEFAULTS = {"num_envs": "from --recipe: 8; tuned, paper 4",
                   "updates_per_step": "from --recipe: 0.25; tuned, paper 0.5",
                   "freeze_encoder_at": "from --recipe: 20000; fast, tuned, paper never",
                   "frozen_batch_size": "from --recipe: 128; others 256",
                   "velocity_weight": "from --recipe: 0.5; paper 1.0",
                   "progress_weight": "from --recipe: 10; paper 1.0",
                   "cloud_history": "from --recipe: 3; frozen, fast, tuned, paper 0",
                   "history_stride": "from --recipe: 3; others 1",
                   "history_points": "from --recipe: 256; others 0 (all)",
                   "n_step": "from --recipe: 3; tuned, paper 1", "pool": "from --recipe: flatten; paper max",
                   "out": "runs/METHOD-WORLD-sSEED"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of ``bevnav train``, generated from the dataclasses: the run's
    (:class:`~bevnav.runs.TrainConfig`), the task's (:class:`~bevnav.task.EnvSpec`) and the
    learner's (:class:`~bevnav.rl.sac.SACConfig`, those with a help text), then the recipe and
    the options of this invocation."""
    from bevnav.rl.sac import SACConfig
    from bevnav.runs import DEFAULT_RECIPE, RECIPES, TrainConfig

    add_dataclass_arguments(p, TrainConfig, defaults=RECIPE_DEFAULTS)
    add_spec_arguments(p, aliases={"max_steps": ("--max-episode-steps",)}, defaults=RECIPE_DEFAULTS)
    add_dataclass_arguments(p, SACConfig, defaults=RECIPE_DEFAULTS)
    p.add_argument("--recipe", default=DEFAULT_RECIPE, choices=sorted(RECIPES),
                   help="defaults of the reward weights, pooling, envs, update ratio, n-step, freeze and past "
                        "clouds: long (the default: frozen-memory keeping 1M rows of latents once frozen, the same run "
                        "until its replay would drop a row, and no decline over 2 hours), frozen-memory (frozen with 3 "
                        "past clouds 0.3 s apart; the fastest to SR 0.8 here, docs/learning_speed.md), frozen (fast, "
                        "then the encoder frozen at step 20000 and actor and critic trained on stored latents), fast "
                        "(tuned's reward and pooling, 8 envs, 0.25 updates per env step, 3-step returns), tuned "
                        "(0.5, 10, flatten, 4 envs, 0.5, 1: what the long runs and bevnav reproduce used) or paper (1, 1, max: eq. 1 and "
                        "eq. 2 as printed); flags win")
    p.add_argument("--resume", metavar="RUN", default=None, help="continue the run in this directory")
    p.add_argument("--time-limit", type=float, default=None, metavar="HOURS",
                   help="stop as Ctrl-C would after this many hours (checkpoint written; exit code 124; "
                        "--resume continues), e.g. inside a cluster job's wall-clock limit")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


#: what ``--resume`` may change; every other option is the run's, read from its config.toml
RESUME_OPTIONS = ("resume", "steps", "no_progress", "time_limit")


def ignored_on_resume(args: argparse.Namespace) -> list[str]:
    """The options given beside ``--resume`` that it would not apply (those differing from their
    defaults), as ``--flag`` names."""
    p = argparse.ArgumentParser()
    add_arguments(p)
    defaults = vars(p.parse_args([]))
    return [option(k) for k, v in vars(args).items()
            if k in defaults and k not in RESUME_OPTIONS and v != defaults[k]]


def run(args: argparse.Namespace) -> int:
    metrics = None  # stays None when the limit came outside the training loop (setting up): nothing to save
    with interrupt_after(args.time_limit) as deadline:
        metrics = _run(args)
    if deadline.expired:
        print(deadline.message("bevnav train"))
        return EXIT_TIME_LIMIT
    print(json.dumps({"final_eval": metrics}, default=float))
    return 0


def _run(args: argparse.Namespace) -> dict:
    from bevnav.runs import read_config
    from bevnav.train import train

    if args.resume:
        ignored = ignored_on_resume(args)
        if ignored:
            raise BevnavError(f"--resume {args.resume}: {', '.join(ignored)} cannot change a run (its settings are "
                              f"in {pathlib.Path(args.resume) / 'config.toml'}); "
                              "only --steps, --no-progress and --time-limit can")
        cfg = read_config(pathlib.Path(args.resume))
        cfg.out = str(args.resume)  # the run may have been moved or copied
        if args.steps is not None:
            try:  # extend (or shorten) the run; checked as new
                cfg = dataclasses.replace(cfg, steps=args.steps)
            except BevnavError as exc:
                raise field_as_flag(exc, args) from None
        return train(cfg, resume=True, progress=not args.no_progress)
    return train(config_from_args(args), progress=not args.no_progress)


def config_from_args(args: argparse.Namespace):
    """The :class:`~bevnav.runs.TrainConfig` of a new run: the flags given, with ``--recipe``'s
    values (:data:`bevnav.runs.RECIPES`) and then the dataclasses' defaults for the others."""
    from bevnav.rl.sac import SACConfig
    from bevnav.runs import TrainConfig, recipe_config

    fields = {**given_fields(args, TrainConfig), **given_spec_fields(args)}
    method, preset = fields.pop("method", "bevnav"), fields.pop("preset", "cpu")
    world = pathlib.Path(str(fields.get("world", "square"))).stem.replace(":", "-")  # proc:clutter:0 -> proc-clutter-0
    fields.setdefault("out", f"runs/{method}-{world}-s{fields.get('seed', 0)}")
    try:
        return recipe_config(method, args.recipe, preset, sac_overrides=given_fields(args, SACConfig), **fields)
    except BevnavError as exc:  # TrainConfig names its field ("num_envs: ..."); the user typed a flag
        raise field_as_flag(exc, args) from None
