"""``bevnav train``: train a method in a world; ``--resume RUN`` continues a run."""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib

HELP = "train a navigation policy (SAC + BEVNav or a baseline); --resume continues a run"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from bevnav.cli import add_spec_arguments
    from bevnav.rl.methods import METHODS, SCALES
    from bevnav.runs import RECIPES

    p.add_argument("--method", default="bevnav", choices=sorted(METHODS), help="method to train (default bevnav)")
    # the task's flags, generated from bevnav.task.EnvSpec; a recipe may set some (flags win)
    add_spec_arguments(p, aliases={"max_steps": ("--max-episode-steps",)},
                       defaults={"velocity_weight": "from --recipe: tuned, fast, frozen 0.5; paper 1.0",
                                 "progress_weight": "from --recipe: tuned, fast, frozen 10; paper 1.0",
                                 "cloud_history": "from --recipe: 0; frozen-memory 3",
                                 "history_stride": "from --recipe: 1; frozen-memory 3",
                                 "history_points": "from --recipe: 0 (all); frozen-memory 256"})
    p.add_argument("--steps", type=int, default=None,
                   help="env steps in total (default 200000; with --resume: a new total to extend the run)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="run directory (default runs/METHOD-WORLD-sSEED)")
    p.add_argument("--preset", default="cpu", choices=list(SCALES), help="network sizes (default cpu)")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda[:N] (default auto)")
    p.add_argument("--num-envs", type=int, default=None,
                   help="parallel envs (one batched vector env; default from --recipe: 4, fast 8)")
    p.add_argument("--updates-per-step", type=float, default=None,
                   help="gradient updates per env step, all envs together (default from --recipe: 0.5, fast 0.25)")
    p.add_argument("--warmup", type=int, default=1000, help="random-action env steps first (default 1000)")
    p.add_argument("--eval-every", type=int, default=10_000, help="env steps between evaluations (default 10000)")
    p.add_argument("--eval-episodes", type=int, default=20, help="episodes per evaluation (default 20)")
    p.add_argument("--checkpoint-every", type=int, default=5_000, help="env steps between checkpoints")
    p.add_argument("--log-every", type=int, default=1_000, help="env steps between loss/throughput log rows")
    p.add_argument("--no-save-buffer", action="store_true", help="do not save the replay buffer with checkpoints")
    p.add_argument("--no-keep-policies", action="store_true",
                   help="do not keep a policy per evaluation under RUN/policies/ (~2 MB each, cpu preset)")
    p.add_argument("--buffer-size", type=int, default=100_000, help="replay capacity in rows (default 100000)")
    p.add_argument("--k", type=int, default=None, help="TCL prediction window K (bevnav; 0 disables TCL)")
    p.add_argument("--aux-rows", type=int, default=None,
                   help="batch rows the SCL/TCL/CURL losses use, sequences for MLR (default 0: all; "
                        "32 at batch 64 halves their cost)")
    p.add_argument("--n-step", type=int, default=None,
                   help="n-step returns for the critic (default from --recipe: 1, the paper's; fast 3)")
    p.add_argument("--freeze-encoder-at", type=int, default=None, metavar="STEP",
                   help="freeze the encoder at this env step and train actor and critic on stored latents "
                        "(SEER; default from --recipe: never, frozen 20000; 0: never)")
    p.add_argument("--frozen-updates-per-step", type=float, default=None,
                   help="gradient updates per env step once frozen (default 1.0)")
    p.add_argument("--frozen-batch-size", type=int, default=None, help="batch size once frozen (default from "
                   "--recipe: 256, frozen 128)")
    p.add_argument("--recipe", default="tuned", choices=sorted(RECIPES),
                   help="defaults of the reward weights, pooling, envs, update ratio and n-step: tuned (0.5, 10, "
                        "flatten, 4 envs, 0.5, 1; what the long runs used, the default), fast (tuned's reward "
                        "and pooling, 8 envs, 0.25, 3-step returns: docs/learning_speed.md), frozen (fast, then "
                        "the encoder frozen at step 20000) or paper (1, 1, max: "
                        "eq. 1 and eq. 2 as printed); flags win; see docs/experiments.md")
    p.add_argument("--pool", default=None, choices=["max", "flatten"],
                   help="BEV latent pooling: max (the paper's eq. 2) or flatten (keeps where obstacles are); "
                        "default from --recipe")
    p.add_argument("--shift", type=float, default=None, help="random-shift magnitude in metres (default 0.01)")
    p.add_argument("--lr-decay-every", type=int, default=None, help="updates between lr halvings (default: none)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (default: all cores)")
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
    from bevnav.cli import option

    p = argparse.ArgumentParser()
    add_arguments(p)
    defaults = vars(p.parse_args([]))
    return [option(k) for k, v in vars(args).items()
            if k in defaults and k not in RESUME_OPTIONS and v != defaults[k]]


def run(args: argparse.Namespace) -> int:
    from bevnav.deadline import EXIT_TIME_LIMIT, interrupt_after

    metrics = None  # stays None when the limit came outside the training loop (setting up): nothing to save
    with interrupt_after(args.time_limit) as deadline:
        metrics = _run(args)
    if deadline.expired:
        print(deadline.message("bevnav train"))
        return EXIT_TIME_LIMIT
    print(json.dumps({"final_eval": metrics}, default=float))
    return 0


def _run(args: argparse.Namespace) -> dict:
    from bevnav.cli import field_as_flag
    from bevnav.errors import BevnavError
    from bevnav.train import train
    from bevnav.runs import read_config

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
    """The :class:`~bevnav.runs.TrainConfig` of a new run: the options, with ``--recipe``'s
    values (:data:`bevnav.runs.RECIPES`) where an option that defaults to it is not given."""
    from bevnav.cli import field_as_flag, given_spec_fields
    from bevnav.errors import BevnavError
    from bevnav.runs import recipe_config

    sac_over = {k: v for k, v in (("k", args.k), ("aux_rows", args.aux_rows), ("shift", args.shift),
                                  ("pool", args.pool), ("n_step", args.n_step),
                                  ("lr_decay_every", args.lr_decay_every)) if v is not None}
    env = given_spec_fields(args)  # else the recipe's (or EnvSpec's default)
    out = args.out or f"runs/{args.method}-{pathlib.Path(env.get('world', 'square')).stem}-s{args.seed}"
    fields = dict(steps=args.steps if args.steps is not None else 200_000,
                  seed=args.seed, out=out, device=args.device, warmup=args.warmup, eval_every=args.eval_every,
                  eval_episodes=args.eval_episodes, checkpoint_every=args.checkpoint_every, log_every=args.log_every,
                  save_buffer=not args.no_save_buffer, keep_policies=not args.no_keep_policies,
                  buffer_size=args.buffer_size, threads=args.threads, **env)
    fields.update({k: getattr(args, k) for k in ("num_envs", "updates_per_step", "freeze_encoder_at",
                                                 "frozen_updates_per_step", "frozen_batch_size")
                   if getattr(args, k) is not None})  # else the recipe's (or the dataclass default)
    try:
        return recipe_config(args.method, args.recipe, args.preset, sac_overrides=sac_over, **fields)
    except BevnavError as exc:  # TrainConfig names its field ("num_envs: ..."); the user typed a flag
        raise field_as_flag(exc, args) from None
