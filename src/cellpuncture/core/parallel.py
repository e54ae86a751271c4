"""How many threads a campaign runs on: the ``--workers`` option, checked once for every campaign."""

from __future__ import annotations

import os
from numbers import Integral

from .errors import ConfigError

MAX_WORKERS = 1024


def thread_count(workers: int | None, jobs: int) -> int:
    """The threads to run ``jobs`` independent jobs on.

    Parameters
    ----------
    workers : int or None
        Threads asked for (``--workers``); ``None``: one per core.
    jobs : int
        Jobs to run (no more threads than jobs are started).

    Raises
    ------
    ConfigError
        For ``workers`` outside 1..1024.

    Examples
    --------
    >>> thread_count(8, 3)  # no more threads than jobs
    3
    >>> thread_count(1, 100)
    1
    """
    if workers is not None and not (isinstance(workers, Integral) and 1 <= workers <= MAX_WORKERS):
        raise ConfigError(f"--workers = {workers!r} is out of range (valid: 1..{MAX_WORKERS})")
    return max(1, min(int(workers or os.cpu_count() or 1), jobs))
