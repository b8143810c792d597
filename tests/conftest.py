import pathlib
import random
import signal
import warnings

import numpy as np
import pytest
import torch


@pytest.fixture(autouse=True)
def _seeded_global_rngs():
    """Every test starts from the same global RNG states. The PyTorch installed here (2.13.0+cpu)
    seeds its default generator at random in each process (``torch.initial_seed()`` differs
    between runs), so a test that drew weights without seeding (a module's init) saw other
    numbers each run, and a tolerance that most draws met failed for some."""
    torch.manual_seed(0)
    np.random.seed(0)
    random.seed(0)

@pytest.fixture(autouse=True)
def _default_sigint(request):
    """Every test starts with Python's own SIGINT handler (Ctrl-C raises KeyboardInterrupt) and
    leaves it so. A suite started in the background (``nohup make test &``) inherits SIGINT
    ignored, and the tests that send themselves SIGINT (the time limit's, Ctrl-C during a
    reproduce) then hung or failed (two CI runs of 2026-12-18, started so). A test that leaves
    another handler, or SIGINT blocked, is named in the warnings summary."""
    def restore(when: str) -> None:
        left = signal.getsignal(signal.SIGINT)
        if left is not signal.default_int_handler:
            warnings.warn(f"{request.node.nodeid}: SIGINT handled by {left!r} {when}: restored")
            signal.signal(signal.SIGINT, signal.default_int_handler)
        if signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, []):  # blocked in this thread
            warnings.warn(f"{request.node.nodeid}: SIGINT blocked {when}: unblocked")
            signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT])

    restore("before it")
    yield
    restore("after it")


OPEN_WORLD = """
[meta]
name = "open"
[bounds]
extent = [-6.0, 6.0, -6.0, 6.0]
[[wall]]
x1 = -5.0
y1 = 5.0
x2 = 5.0
y2 = 5.0
thickness = 0.2
height = 1.0
[spawn]
region = [-4.0, 4.0, -4.0, 4.0]
goal_distance = [1.0, 6.0]
clearance = 0.1
"""


@pytest.fixture
def open_world(tmp_path) -> pathlib.Path:
    """A 12 x 12 m world with one wall at y = 5."""
    p = tmp_path / "open.toml"
    p.write_text(OPEN_WORLD)
    return p
