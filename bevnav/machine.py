"""What a timing depends on: the machine a benchmark or a training ran on.

This project's 2-core machines differ: a ``sac-b`` update (the same code, training paused) took
64-68 ms on the machine of 2026-12-14 and 77-117 ms on that of 2026-12-17, which also swung
within an hour. A figure is only comparable with one from the same machine, so every benchmark
JSON carries :func:`machine_info` and every training run appends it, with the code version, to
``machines.csv`` at each (re)start (:func:`log_machine`).
"""

from __future__ import annotations

import csv
import datetime
import functools
import io
import os
import pathlib
import platform

from bevnav import __version__
from bevnav.atomic import atomic_write_text

MACHINE_FIELDS = ("step", "utc", "cpu", "cpu_capability", "cpus", "platform", "torch", "code")


@functools.lru_cache(maxsize=1)
def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``, read once per process), else what :mod:`platform` knows."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """``"bevnav 0.1.0"``, plus ``" git <commit>"`` where the package runs from a git checkout
    (``"+dirty"`` when tracked files under ``bevnav/`` have uncommitted changes).

    Why an evaluation records it: the same policy on the same episodes is deterministic for one
    code version (any thread count), but a change that only moves float rounding flips a few
    episodes that graze an obstacle (docs/experiments.md, "How far float rounding moves an
    evaluation"), so a number is reproducible bit for bit only with its commit. Read once per
    process (:mod:`bevnav.evaluate` asks at import, when the code is loaded), so a long run that
    outlives a commit keeps naming the code it runs."""
    import subprocess

    version = f"bevnav {__version__}"
    root = pathlib.Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return version  # an installed copy: no checkout to ask
    git = lambda *a: subprocess.run(["git", "-C", str(root), *a], capture_output=True, text=True, timeout=10)
    try:
        head = git("rev-parse", "--short=12", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", "bevnav")
    except (OSError, subprocess.SubprocessError):
        return version
    if head.returncode != 0:
        return version
    return f"{version} git {head.stdout.strip()}" + ("+dirty" if dirty.stdout.strip() else "")


#: The source an evaluation's numbers depend on: the simulator and its scenarios, the env, the
#: encoders, the agent, the episode loop and policy loading. Nothing else (commands, reports,
#: benchmarks, ROS, docs) can move an evaluation, so two commits with these files alike evaluate
#: alike: :func:`eval_code` names them, and ``--same-code`` compares that, not the commit.
EVAL_CODE = ("bevnav/sim", "bevnav/envs", "bevnav/perception", "bevnav/rl", "bevnav/task.py", "bevnav/evaluate.py",
             "bevnav/train.py")
EVAL_CODE_SUFFIXES = (".py", ".toml")


def _fingerprint(entries) -> str:
    """12 hex digits naming a set of ``(path, git blob id)`` pairs, whatever their order."""
    import hashlib

    lines = "".join(f"{path} {blob}\n" for path, blob in sorted(entries))
    return hashlib.sha256(lines.encode()).hexdigest()[:12]


def _is_eval_source(path: str) -> bool:
    return path.endswith(EVAL_CODE_SUFFIXES) and "__pycache__" not in path


@functools.lru_cache(maxsize=1)
def eval_code(root: str | None = None) -> str:
    """The fingerprint of this copy's :data:`EVAL_CODE` files: each file's git blob id (computed
    here, so an installed copy without git has one too), hashed with its path. Equal to
    :func:`eval_code_at` of a commit whose files these are. Read once per process, like
    :func:`code_version`."""
    import hashlib

    base = pathlib.Path(root) if root else pathlib.Path(__file__).resolve().parent.parent
    entries = []
    for rel in EVAL_CODE:
        top = base / rel
        for f in sorted([top] if top.is_file() else top.rglob("*")):
            path = f.relative_to(base).as_posix()
            if f.is_file() and _is_eval_source(path):
                data = f.read_bytes()
                entries.append((path, hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()))
    return _fingerprint(entries)


@functools.lru_cache(maxsize=64)
def eval_code_at(commit: str) -> str | None:
    """:func:`eval_code` of a commit of this checkout (``git ls-tree``), or None when git cannot
    say (no checkout, a commit it does not have)."""
    import subprocess

    root = pathlib.Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return None
    try:
        out = subprocess.run(["git", "-C", str(root), "ls-tree", "-r", commit, "--", *EVAL_CODE],
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0 or not out.stdout.strip():
        return None
    entries = []
    for line in out.stdout.splitlines():  # "<mode> blob <id>\t<path>"
        meta, path = line.split("\t", 1)
        if _is_eval_source(path):
            entries.append((path, meta.split()[2]))
    return _fingerprint(entries)


def machine_info(**extra) -> dict:
    """CPU model, the widest vector instructions PyTorch's kernels use here (``AVX2``,
    ``AVX512``, ...), core count, OS build, PyTorch and bevnav versions (:func:`code_version`);
    ``extra`` keys are added."""
    import torch

    info = {"platform": platform.platform(), "cpu": cpu_model(),
            "cpu_capability": torch.backends.cpu.get_cpu_capability(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "torch": torch.__version__, "code": code_version()}
    info.update(extra)
    return info


def loadavg() -> float | None:
    """The 1-minute load average (other processes skew timings), None where the OS has none."""
    return round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None


def log_machine(out: pathlib.Path, step: int) -> None:
    """Append this machine and code version to ``out/machines.csv``: a run's rates
    (``losses.csv``) are read against the machine that logged them, a resumed run may have
    moved, and its policy was trained by the code versions listed (one per start)."""
    info = machine_info()
    utc = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    row = {"step": step, "utc": utc, **{k: info[k] for k in MACHINE_FIELDS[2:]}}
    path = pathlib.Path(out) / "machines.csv"
    old = None  # the rows of a file written before a column was added, to rewrite with today's header
    if path.exists():
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            if tuple(reader.fieldnames or ()) != MACHINE_FIELDS:
                old = list(reader)
        if old is None:
            with open(path, "a", newline="") as f:
                csv.DictWriter(f, MACHINE_FIELDS).writerow(row)
            return
    text = io.StringIO()  # a new file, or the old rows with "" in the new columns, then this start
    w = csv.DictWriter(text, MACHINE_FIELDS, restval="", extrasaction="ignore")
    w.writeheader()
    w.writerows((old or []) + [row])
    atomic_write_text(path, text.getvalue())
