"""The compiled-kernel cache is keyed on the package's sources (no stale inlined helpers)."""

import os
import subprocess
import sys

from cellpuncture._numba_cache import source_hash


def test_cache_dir_is_keyed_on_the_sources(tmp_path):
    """Where the user has not chosen one (run in a fresh process, so that a NUMBA_CACHE_DIR of the
    shell running the tests does not decide it)."""
    h = source_hash()
    assert h == source_hash() and len(h) == 16
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    code = "import cellpuncture, os, numba; print(os.environ['NUMBA_CACHE_DIR']); print(numba.config.CACHE_DIR)"
    env_dir, numba_dir = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                        check=True).stdout.split()
    assert env_dir == numba_dir and env_dir.startswith(str(tmp_path / "cellpuncture" / "numba"))
    assert env_dir.endswith(h)


def test_a_users_cache_dir_is_respected(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", "import cellpuncture, os; print(os.environ['NUMBA_CACHE_DIR'])"],
                         env=env, capture_output=True, text=True, check=True).stdout.strip()
    assert out == str(tmp_path)
