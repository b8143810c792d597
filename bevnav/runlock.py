"""One training per run directory at a time.

Two processes training the same directory (``bevnav reproduce table1`` and ``table3`` side by
side share the bevnav K = 3 runs; a reproduce started twice) would interleave their
checkpoints, replay buffers and CSV rows. :func:`run_lock` takes an advisory ``flock`` on
``<run>/.lock`` for the whole training and writes the holder's pid into it; the kernel drops
the lock when the process ends, crashed or not, so a stale file never blocks a resume.

``flock`` is POSIX; where ``fcntl`` is missing (Windows) there is no lock. On a network
filesystem (a Ray cluster's shared ``--out``) whether ``flock`` is seen by other machines
depends on the filesystem (NFSv4 does, some FUSE mounts do not).
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import time

from bevnav.errors import BevnavError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

LOCK_NAME = ".lock"


class RunLocked(BevnavError):
    """The run directory is being trained by another process."""


def _holder_pid(path: pathlib.Path) -> int | None:
    try:
        return int(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def _try_lock(fd: int) -> bool:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False


@contextlib.contextmanager
def run_lock(out):
    """Hold ``<out>/.lock`` while the block runs; :class:`RunLocked` if another process has it."""
    out = pathlib.Path(out)
    if fcntl is None:
        yield
        return
    path = out / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        if not _try_lock(fd):
            pid = _holder_pid(path)
            raise RunLocked(f"{out}: another process{f' (pid {pid})' if pid else ''} is training this run; "
                            "wait for it to end or stop it (Ctrl-C writes its checkpoint), then resume")
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        os.close(fd)  # releases the lock; the file stays (unlinking it could race a new holder)


def lock_holder(out) -> int | None:
    """The pid training ``out`` now (0 when it cannot be read), or None when nobody is."""
    path = pathlib.Path(out) / LOCK_NAME
    if fcntl is None or not path.exists():
        return None
    fd = os.open(path, os.O_RDONLY)
    try:
        if _try_lock(fd):
            fcntl.flock(fd, fcntl.LOCK_UN)
            return None
        return _holder_pid(path) or 0
    finally:
        os.close(fd)


def wait_for_unlock(run_dirs: list[pathlib.Path], timeout: float = 600.0, poll: float = 0.2) -> list[pathlib.Path]:
    """Wait until no process trains any of ``run_dirs`` (:func:`lock_holder`), at
    most ``timeout`` seconds; returns those still held then."""
    deadline = time.monotonic() + timeout
    held = [d for d in run_dirs if lock_holder(d) is not None]
    while held and time.monotonic() < deadline:
        time.sleep(poll)
        held = [d for d in held if lock_holder(d) is not None]
    return held
