"""A training run's logs: the CSV files (``train.csv``, ``eval.csv``, ``losses.csv``) and their
columns, TensorBoard, and the clock that counts training seconds without the evaluations."""

from __future__ import annotations

import contextlib
import csv
import io
import math
import pathlib
import time

from bevnav.atomic import atomic_write_text
from bevnav.rl.aux_losses import AUX_LOSSES


class CSVLog:
    """Appends rows to a CSV file, writing the header once."""

    def __init__(self, path: pathlib.Path, fields: list[str]):
        self.path, self.fields = path, fields
        if path.exists() and path.stat().st_size:  # a resumed run keeps its file's columns (older code wrote fewer)
            with path.open(newline="") as f:
                self.fields = next(csv.reader(f))
        else:
            with path.open("w", newline="") as f:
                csv.writer(f).writerow(fields)

    def write(self, row: dict) -> None:
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow([row.get(k, "") for k in self.fields])

    def drop_after(self, step: int) -> int:
        """Remove the rows logged after ``step`` (a resumed run repeats them); returns how many."""
        return drop_rows_after(self.path, step)


def drop_rows_after(path: pathlib.Path, step: int) -> int:
    """Remove the rows of a step-first CSV log (train.csv, eval.csv, losses.csv) after ``step``,
    atomically; returns how many (0 for a missing file)."""
    if not path.exists():
        return 0
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    keep = rows[:1] + [r for r in rows[1:] if r and float(r[0]) <= step]
    if len(keep) == len(rows):
        return 0
    text = io.StringIO(newline="")
    csv.writer(text).writerows(keep)
    atomic_write_text(path, text.getvalue())
    return len(rows) - len(keep)


def loss_fields() -> list[str]:
    """Columns of losses.csv: one ``<name>_loss`` per registered auxiliary loss."""
    return (["step", "updates", "critic_loss", "actor_loss", "alpha", "entropy", "q"]
            + [f"{name}_loss" for name in AUX_LOSSES] + ["env_steps_per_s", "updates_per_s", "lr"]
            + [f"{phase}_share" for phase in PHASES])


#: the parts of a training iteration whose share of the interval's wall-clock losses.csv logs:
#: replay sampling and gradient updates, the policy's forward pass, the envs' step (what an
#: actor-learner split could overlap), and the replay insert
PHASES = ("update", "act", "env", "store")


#: ``wall_time``: seconds since the start, evaluations included; ``train_s``: seconds of training
#: (evaluations excluded, summed over resumes: what ``eval_every_s`` and ``time_budget_s`` count);
#: ``eval_s``: this evaluation's own seconds
EVAL_FIELDS = ["step", "sr", "velocity", "spl", "reward", "collision_rate", "timeout_rate", "time_to_goal",
               "wall_time", "train_s", "eval_s"]
TRAIN_FIELDS = ["step", "return", "length", "success", "collision", "timeout"]


def next_mark(x: float, every: float) -> float:
    """The first multiple of ``every`` after ``x`` (the next log, evaluation or checkpoint)."""
    return (x // every + 1) * every


class TrainClock:
    """Seconds of training: wall-clock since the start plus ``offset`` (earlier starts), less the
    spans run inside :meth:`excluded` (evaluations), so a wall-clock budget or evaluation mark
    measures learning, not the cost of measuring it."""

    def __init__(self, offset: float = 0.0):
        self.t0, self.offset, self.paused = time.perf_counter(), offset, 0.0

    def train_s(self) -> float:
        return self.offset + time.perf_counter() - self.t0 - self.paused

    @contextlib.contextmanager
    def excluded(self):
        """Time the block apart: ``with clock.excluded() as took: ...``, then ``took["s"]``."""
        took, t = {"s": 0.0}, time.perf_counter()
        try:
            yield took
        finally:
            took["s"] = time.perf_counter() - t
            self.paused += took["s"]


def round_log(v):
    """A float rounded to 4 places for the logs (NaN and inf kept)."""
    return round(v, 4) if isinstance(v, float) and math.isfinite(v) else v


def tensorboard_writer(path: pathlib.Path):
    """A TensorBoard ``SummaryWriter`` at ``path``, or None where tensorboard is not installed."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional: CSV logs are always written
        return None
    return SummaryWriter(str(path))
