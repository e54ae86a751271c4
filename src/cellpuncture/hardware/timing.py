"""Waiting for a period's start on the wall clock: the one wait of every real-time loop here (the
controller's loop, the puncture on a rig, a DAQ stage's move and the emulator)."""

from __future__ import annotations

import time


def wait_until(t_target: float, spin_s: float = 1e-3) -> None:
    """Sleep, then spin the last ``spin_s``, until ``time.perf_counter() >= t_target``.

    The controller loop spins 1 ms (the OS's sleep wakes up to 0.5 ms late);
    the emulator spins 0.3 ms, so that the two do not hold both cores of a small
    machine busy.
    """
    while True:
        rest = t_target - time.perf_counter()
        if rest <= 0:
            return
        if rest > spin_s + 0.2e-3:
            time.sleep(rest - spin_s)
