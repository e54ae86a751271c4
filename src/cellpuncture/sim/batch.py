"""Many closed loops at once (seeds, parameter sets), spread over the cores.

The compiled loop releases the GIL (``nogil``), so a thread pool runs the
loops in parallel without copying arrays between processes.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

from ..control.base import Controller
from ..core.parallel import thread_count
from ..core.results import Run
from ..plant.catalogue import PlantConfig
from .engine import prepare
from .references import Reference


@dataclass
class Job:
    """One closed loop of a batch (arguments of :func:`~cellpuncture.sim.engine.prepare`)."""

    controller: Controller
    reference: Reference
    plant: PlantConfig
    options: dict = field(default_factory=dict)


def run_batch(jobs: list[Job], *, workers: int | None = None) -> list[Run]:
    """Run every job; results in the order of ``jobs``.

    Parameters
    ----------
    jobs : list of Job
        The closed loops.
    workers : int, optional
        Threads (1..1024); default the number of cores.

    Raises
    ------
    ConfigError
        For ``workers`` out of range.
    """
    n = thread_count(workers, len(jobs))
    sims = [prepare(j.controller, j.reference, j.plant, **j.options) for j in jobs]
    if n == 1:
        return [s.run() for s in sims]
    with ThreadPoolExecutor(max_workers=n) as pool:
        return list(pool.map(lambda s: s.run(), sims))
