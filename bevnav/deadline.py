"""``--time-limit``: stop long work after a wall-clock budget, as Ctrl-C would.

For cluster jobs with a wall-clock limit (SLURM, PBS) and for shared machines: when the time is
up, SIGINT is delivered to this process, so trainings finish their iteration, write their
checkpoint and stop (``bevnav train``'s Ctrl-C path; under ``bevnav reproduce`` every running
Ray task is cancelled the same way), and the same command later continues where it stopped.
Leave the checkpoint and the evaluations a margin: the limit is when stopping starts.
"""

from __future__ import annotations

import contextlib
import signal
import threading

from bevnav.errors import BevnavError

#: the exit code of a command stopped by its time limit (as coreutils' ``timeout``)
EXIT_TIME_LIMIT = 124


class Deadline:
    """What :func:`interrupt_after` yields: ``expired`` turns True when the limit is reached."""

    def __init__(self, hours: float | None):
        self.hours = hours
        self.expired = False

    def message(self, command: str) -> str:
        return (f"{command}: time limit of {self.hours:g} h reached: stopped after the checkpoints; "
                "run the same command again to continue")


@contextlib.contextmanager
def interrupt_after(hours: float | None):
    """Within the block, deliver SIGINT to this process ``hours`` from now (``None``: never).

    Main thread only (Python's signal handlers run there). The SIGINT goes to whatever handler
    is installed when the time comes: ``train``'s (checkpoint, stop) or the default one, whose
    ``KeyboardInterrupt`` the block then ends with quietly (a Ctrl-C before the limit still
    propagates). Check ``expired`` after the block. ``hours <= 0`` is a one-line error.
    """
    deadline = Deadline(hours)
    if hours is None:
        yield deadline
        return
    if hours <= 0:
        raise BevnavError(f"--time-limit: must be > 0 hours, got {hours:g}")
    if threading.current_thread() is not threading.main_thread():
        raise RuntimeError("interrupt_after: signals can be set only from the main thread")

    def _expire(signum, frame):
        deadline.expired = True
        signal.raise_signal(signal.SIGINT)

    old = signal.signal(signal.SIGALRM, _expire)
    signal.setitimer(signal.ITIMER_REAL, hours * 3600.0)
    try:
        yield deadline
    except KeyboardInterrupt:
        if not deadline.expired:
            raise
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)
