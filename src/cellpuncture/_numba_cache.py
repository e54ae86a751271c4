"""Where numba keeps the compiled kernels: a directory keyed by a hash of the package's sources.

numba's on-disk cache is keyed on each kernel's own file, but our kernels
inline helpers and module constants from other files (``control/tde.py``,
``estimation/red.py``...), whose values the cache freezes: after editing one of
those, a kernel in an unchanged file would load its stale machine code.
Keying the whole cache on the sources makes every edit (or upgrade) start a
fresh cache.  ``NUMBA_CACHE_DIR`` set by the user is respected.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path


def source_hash() -> str:
    """A short hash of every ``.py`` file of the package (names and contents)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha1()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _prune(base: Path, keep: int) -> None:
    """Best effort: remove all but the ``keep`` most recently used cache directories."""
    import shutil

    try:
        dirs = sorted((d for d in base.iterdir() if d.is_dir()), key=lambda d: d.stat().st_mtime, reverse=True)
        for d in dirs[keep:]:
            shutil.rmtree(d, ignore_errors=True)
    except OSError:
        pass


def configure_numba_cache(version: str) -> str | None:
    """Point numba's cache at ``~/.cache/cellpuncture/numba/<version>-<hash>`` unless the user chose one."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "cellpuncture" / "numba"
    path = base / f"{version}-{source_hash()}"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:  # read-only home: fall back to numba's default (next to the sources)
        return None
    _prune(base, keep=4)
    os.environ["NUMBA_CACHE_DIR"] = str(path)
    try:  # numba already imported by the caller: update its live configuration too
        import sys

        if "numba" in sys.modules:
            sys.modules["numba"].config.CACHE_DIR = str(path)
    except AttributeError:
        pass
    return str(path)
