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


def recipe_defaults() -> dict[str, str]:
    """``--help``'s default for each field a recipe (:data:`bevnav.runs.RECIPES`) sets: the default
    recipe's value, then the recipes whose value differs, e.g. ``from --recipe: 8; paper, tuned 4``
    (0 is the fields' "off": never frozen, all points, the replay's own size)."""
    from bevnav.runs import DEFAULT_RECIPE, RECIPE_FIELDS, RECIPES, config_field, recipe_config

    configs = {name: recipe_config(recipe=name) for name in RECIPES}
    texts = {"out": "runs/METHOD-WORLD-sSEED"}
    for name in RECIPE_FIELDS:
        default = config_field(configs[DEFAULT_RECIPE], name)
        others: dict = {}
        for recipe, cfg in configs.items():
            if (value := config_field(cfg, name)) != default:
                others.setdefault(value, []).append(recipe)
        texts[name] = "; ".join([f"from --recipe: {default}"]
                                + [f"{', '.join(sorted(recipes))} {v}" for v, recipes in others.items()])
    return texts


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of ``bevnav train``, generated from the dataclasses: the run's
    (:class:`~bevnav.runs.TrainConfig`), the task's (:class:`~bevnav.task.EnvSpec`) and the
    learner's (:class:`~bevnav.rl.sac.SACConfig`, those with a help text), then the recipe and
    the options of this invocation."""
    from bevnav.rl.sac import SACConfig
    from bevnav.runs import DEFAULT_RECIPE, RECIPE_SUMMARY, RECIPES, TrainConfig

    defaults = recipe_defaults()
    add_dataclass_arguments(p, TrainConfig, defaults=defaults)
    add_spec_arguments(p, aliases={"max_steps": ("--max-episode-steps",)}, defaults=defaults)
    add_dataclass_arguments(p, SACConfig, defaults=defaults)
    p.add_argument("--recipe", default=DEFAULT_RECIPE, choices=sorted(RECIPES),
                   help="defaults of the reward weights, pooling, envs, update ratio, n-step, freeze and past clouds "
                        "(flags win): " + "; ".join(f"{name} ({text})" for name, text in RECIPE_SUMMARY.items())
                        + f". Default: {DEFAULT_RECIPE}; docs/learning_speed.md")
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
