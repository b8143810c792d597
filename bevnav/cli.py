"""The ``bevnav`` command line: one subcommand per job, each in ``bevnav/commands/<name>.py``.

A command module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.
Modules are imported only when their command runs, so ``bevnav --help`` stays fast and a
command's heavy imports (torch, matplotlib) never slow the others.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from bevnav.errors import BevnavError
from bevnav.task import EnvSpec

# name -> module under bevnav.commands; add a line here to add a command.
COMMANDS = {
    "train": "train",
    "eval": "eval",
    "plot": "plot",
    "render": "render",
    "map": "map",
    "bench": "bench",
    "reproduce": "reproduce",
    "compare": "compare",
    "export": "export",
    "ros-node": "ros_node",
    "ros-sim": "ros_sim",
}

# One-line descriptions, kept here so `bevnav --help` imports nothing heavy.
HELPS = {
    "train": "train a navigation policy (SAC + BEVNav or a baseline); --resume continues a run",
    "eval": "evaluate a policy: SR, velocity, SPL, reward (+ CIs) on a fixed episode set; JSON, plot, video",
    "plot": "plot learning curves (eval SR and return, training success, losses) of run directories",
    "render": "draw a world (top-down + point cloud) to PNG, or drive it and record a video",
    "map": "write a world as a ROS map_server map (YAML + PGM) that bevnav reads back as a world",
    "bench": "run a benchmark (sim, crowd, encoders, learner, train, learning, onnx) and print its JSON",
    "reproduce": "re-run the paper's tables (train all methods x seeds on Ray, evaluate, write Markdown)",
    "compare": "compare two groups of runs on the same fixed episodes: paired successes, exact McNemar p",
    "export": "export a trained policy to ONNX (cloud, goal, previous action -> action; onnxruntime, no torch)",
    "ros-node": "drive a ROS robot with a trained policy (PointCloud2 + Odometry + goal -> Twist)",
    "ros-sim": "the embedded simulator as a ROS node (PointCloud2, Odometry, markers; takes Twist)",
}


class UserError(Exception):
    """A mistake in the user's input: printed as one line, exit code 2, no traceback."""


def option(attr: str) -> str:
    """The flag of an argparse attribute, as typed: ``num_envs`` -> ``--num-envs``."""
    return f"--{attr.replace('_', '-')}"


def add_dataclass_arguments(p: argparse.ArgumentParser, cls, names=None, defaults: dict | None = None,
                            aliases: dict | None = None) -> None:
    """One ``--flag`` per field of the dataclass ``cls`` (``names``: those fields; default: every
    field with a help text), generated from it: type from the field's default, help, choices (a
    callable reading a registry) and metavar from its metadata. A field that defaults to True
    becomes ``--no-NAME``. Flags default to None, so :func:`given_fields` knows which were given;
    the help names the field's default, or ``defaults[name]`` (a phrase, e.g. "the policy's
    training world"). ``aliases``: extra spellings of a flag (field -> option strings)."""
    import dataclasses

    for f in dataclasses.fields(cls):
        meta = f.metadata
        if (names is None and "help" not in meta) or (names is not None and f.name not in names):
            continue
        default = (defaults or {}).get(f.name, f.default)
        if f.default is True:  # an option that is on unless switched off
            p.add_argument(f"--no-{f.name.replace('_', '-')}", dest=f.name, action="store_const", const=False,
                           default=None, help=meta.get("help", f.name))
            continue
        kw = {"type": type(f.default), "default": None, "help": f"{meta.get('help', f.name)} (default {default})"}
        if "choices" in meta:
            kw["choices"] = meta["choices"]()
        if "metavar" in meta:
            kw["metavar"] = meta["metavar"]
        p.add_argument(option(f.name), *(aliases or {}).get(f.name, ()), dest=f.name, **kw)


def given_fields(args: argparse.Namespace, cls) -> dict:
    """The flag fields (those with a help text) of dataclass ``cls`` among ``args`` that were
    given (not None)."""
    import dataclasses

    return {f.name: getattr(args, f.name) for f in dataclasses.fields(cls)
            if "help" in f.metadata and getattr(args, f.name, None) is not None}


def add_spec_arguments(p: argparse.ArgumentParser, names=None, defaults: dict | None = None,
                       aliases: dict | None = None) -> None:
    """:func:`add_dataclass_arguments` of :class:`bevnav.task.EnvSpec`: the task's flags (every
    field with a help text, or ``names``); choices from the registries (sensors, collision models)."""
    add_dataclass_arguments(p, EnvSpec, names, defaults, aliases)


def given_spec_fields(args: argparse.Namespace) -> dict:
    """The :class:`~bevnav.task.EnvSpec` fields among ``args`` that were given (not None)."""
    return given_fields(args, EnvSpec)


def spec_from_args(args: argparse.Namespace, base=None):
    """``base`` (a :class:`~bevnav.task.EnvSpec`; default EnvSpec()) with the task's flags given in
    ``args``; a bad value is a :class:`UserError` naming its flag."""
    try:
        return (base or EnvSpec()).replace(**given_spec_fields(args))
    except BevnavError as exc:  # EnvSpec names its field ("cloud_history: ..."); the user typed a flag
        raise field_as_flag(exc, args) from None


def require_positive(args: argparse.Namespace, *flags: str) -> None:
    """:class:`UserError` naming the first of ``flags`` (attribute names, e.g. ``num_envs``) whose
    value is below 1; None (not given) passes."""
    for flag in flags:
        value = getattr(args, flag)
        if value is not None and value < 1:
            raise UserError(f"{option(flag)}: must be >= 1, got {value}")


def field_as_flag(exc: Exception, args: argparse.Namespace, renames: dict[str, str] | None = None) -> UserError:
    """A config check's ``"field: why"`` (e.g. TrainConfig's ``num_envs: must be >= 1``) as the
    user typed it: ``"--num-envs: why"`` when ``field`` (or its flag in ``renames``, field ->
    attribute) is one of ``args``' options; the message unchanged otherwise."""
    field, sep, why = str(exc).partition(": ")
    flag = (renames or {}).get(field, field)
    if sep and hasattr(args, flag):
        return UserError(f"{option(flag)}: {why}")
    return UserError(str(exc))


def output_paths(**paths: str | None) -> None:
    """Make the folders of a command's output files (``flag=path``; None: not asked for) before
    the work that fills them, so that a bad path fails in one line now rather than after a long
    evaluation. :class:`UserError` naming the flag when a folder cannot be made or the path is a directory."""
    import pathlib

    for flag, path in paths.items():
        if path is None:
            continue
        p = pathlib.Path(path)
        if p.is_dir():
            raise UserError(f"{option(flag)} {path}: is a directory, not a file")
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"{option(flag)} {path}: cannot make its folder ({exc.strerror})") from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bevnav",
        description="bevnav: learning robot navigation from 3D point clouds in bird's-eye view.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        sub.add_parser(name, help=HELPS[name], add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        if argv and argv[0] not in ("-h", "--help"):
            parser.print_usage(sys.stderr)
            print(f"bevnav: error: unknown command {argv[0]!r} (choose from {', '.join(COMMANDS)})",
                  file=sys.stderr)
            return 2
        parser.print_help()
        return 0
    name = argv[0]
    module = importlib.import_module(f"bevnav.commands.{COMMANDS[name]}")
    cmd_parser = argparse.ArgumentParser(prog=f"bevnav {name}", description=module.HELP)
    module.add_arguments(cmd_parser)
    args = cmd_parser.parse_args(argv[1:])
    args.argv = argv[1:]  # as typed, for commands that record how they were called (reproduce)

    try:
        return run_tool(lambda: module.run(args), prog=f"bevnav {name}")
    except (BevnavError, UserError) as exc:
        print(f"bevnav {name}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file that cannot be read or written: its name and why, no traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"bevnav {name}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1


def run_tool(main, prog: str | None = None) -> int:
    """Run ``main()`` (a ``bevnav`` command's, or a ``tools/`` script's): its return code, and
    no traceback when it is stopped with Ctrl-C (130, "``prog``: interrupted") or its output is
    piped into ``head`` (``bevnav reproduce all --dry-run | head``: 141, the shell's code for
    SIGPIPE; stdout then points at /dev/null, so that the interpreter's exit flush does not fail
    again)."""
    try:
        return int(main() or 0)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted" if prog else "interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - open until the interpreter exits
        return 141


if __name__ == "__main__":
    sys.exit(main())
