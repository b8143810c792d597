"""numba's ``njit`` and ``prange``, with the compile cache in a folder named by the kernels' source.

numba's own cache (``cache=True``) sits in ``__pycache__`` beside each module and is checked
against that one module's timestamp and size only, not against the helpers it inlines
(``inline="always"``) or the kernels of other modules it calls. We saw a long-lived checkout
evaluate a commit differently (returns by ~1e-6) from a fresh one until its cache files were
removed. Importing this module points numba's cache (``NUMBA_CACHE_DIR``) at
``~/.cache/bevnav/numba/HASH``, HASH taken over the source of every kernel module and numba's
version, so an edit to any of them compiles afresh and two checkouts share compiled code only
where their kernels are the same. A ``NUMBA_CACHE_DIR`` the user set wins. Every module with
numba kernels imports ``njit`` from here, not from numba.
"""

from __future__ import annotations

import hashlib
import os
import pathlib

import numba
from numba import njit, prange  # noqa: F401 - re-exported: the kernels' one import of numba

#: the modules that hold numba kernels, relative to the package (a test checks the list is whole)
KERNEL_MODULES = ("sim/crowd.py", "sim/geometry.py", "sim/planner.py", "sim/sensors.py",
                  "perception/pillar_kernels.py", "perception/rulebook_kernels.py")


def kernel_source_hash() -> str:
    """16 hex digits of SHA-256 over numba's version and the kernel modules' bytes."""
    package = pathlib.Path(__file__).parent
    digest = hashlib.sha256(numba.__version__.encode())
    for name in KERNEL_MODULES:
        digest.update(name.encode() + b"\0" + (package / name).read_bytes())
    return digest.hexdigest()[:16]


def cache_dir() -> pathlib.Path:
    """Where compiled kernels go: ``$XDG_CACHE_HOME/bevnav/numba/HASH`` (``~/.cache`` by default)."""
    base = pathlib.Path(os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache")
    return base / "bevnav" / "numba" / kernel_source_hash()


if not os.environ.get("NUMBA_CACHE_DIR"):
    # through the environment, so that numba's config reloads and child processes keep it
    os.environ["NUMBA_CACHE_DIR"] = str(cache_dir())
    numba.core.config.reload_config()
