"""The compiled-kernel cache is keyed on the package's sources (no stale inlined helpers)."""

import os
import subprocess
import sys

from cellpuncture._numba_cache import source_hash


def test_cache_dir_is_keyed_on_the_sources():
    h = source_hash()
    assert h == source_hash() and len(h) == 16
    assert os.environ["NUMBA_CACHE_DIR"].endswith(h)
    import numba

    assert numba.config.CACHE_DIR == os.environ["NUMBA_CACHE_DIR"]


def test_a_users_cache_dir_is_respected(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", "import cellpuncture, os; print(os.environ['NUMBA_CACHE_DIR'])"],
                         env=env, capture_output=True, text=True, check=True).stdout.strip()
    assert out == str(tmp_path)
