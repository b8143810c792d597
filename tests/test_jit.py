"""The numba cache folder (bevnav.jit): keyed by every kernel module's source, the user's wins."""

import os
import pathlib
import subprocess
import sys

import bevnav
from bevnav import jit

ROOT = pathlib.Path(bevnav.__file__).parent


def test_every_module_with_kernels_is_hashed_and_takes_njit_from_bevnav_jit():
    with_kernels = {str(f.relative_to(ROOT)) for f in ROOT.rglob("*.py")
                    if "@njit" in f.read_text() or "njit(" in f.read_text()} - {"jit.py"}
    assert with_kernels == set(jit.KERNEL_MODULES)
    for name in jit.KERNEL_MODULES:
        text = (ROOT / name).read_text()
        assert "from bevnav.jit import" in text and "from numba import" not in text, name


def test_the_cache_folder_follows_the_kernels_source(tmp_path, monkeypatch):
    package = tmp_path / "pkg"
    for name in jit.KERNEL_MODULES:
        (package / name).parent.mkdir(parents=True, exist_ok=True)
        (package / name).write_bytes((ROOT / name).read_bytes())
    monkeypatch.setattr(jit, "__file__", str(package / "jit.py"))
    same = jit.kernel_source_hash()
    assert same == jit.kernel_source_hash() and len(same) == 16
    with open(package / "sim/geometry.py", "a") as f:
        f.write("\n# an edit\n")
    assert jit.kernel_source_hash() != same
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert jit.cache_dir() == tmp_path / "cache" / "bevnav" / "numba" / jit.kernel_source_hash()


def _numba_cache_dir(env: dict) -> str:
    code = "import bevnav.sim.geometry, numba; print(numba.config.CACHE_DIR)"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          check=True).stdout.strip()


def test_kernels_compile_into_the_hashed_folder_unless_the_user_named_one(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    assert _numba_cache_dir(env) == str(tmp_path / "bevnav" / "numba" / jit.kernel_source_hash())
    assert _numba_cache_dir({**env, "NUMBA_CACHE_DIR": str(tmp_path / "mine")}) == str(tmp_path / "mine")
