"""A row's files, written as the row goes: nothing a finished puncture recorded is lost to what comes after.

For a row of embryos on a rig (:func:`~cellpuncture.puncture.rig_campaign.row_on_rig`) in a
directory:

* ``rig_puncture_NNN.h5``: each embryo's record (:func:`~cellpuncture.puncture.rig_loop.write_rig_record`),
  written the moment its puncture ends;
* ``embryos.csv``: one line per embryo (um, mN, s), appended, flushed and synced to the disk with it;
* ``row.json``: the row's configuration and progress (``punctured``, ``next_embryo``,
  ``complete``, ``stop_reason``; the summary once the row ends), replaced whole (a temporary file
  renamed over it) after each embryo, so a reader never sees half of it.

A row killed mid-way (power, a crash, a second Ctrl-C) leaves every embryo before the one under
way on the disk and ``row.json`` saying ``"complete": false`` with the last embryo written.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ..core.errors import ConfigError
from .rig_loop import RigPuncture, write_rig_record

ROW_FILE = "row.json"
CSV_FILE = "embryos.csv"


def _jsonable(v: Any) -> Any:
    return v if isinstance(v, (str, int, float, bool, type(None))) else str(v)


class RowRecorder:
    """Writes a row's files as it goes (see the module).

    Parameters
    ----------
    out : Path
        The directory (created).
    config : dict
        What the row was run with (JSON; recorded in ``row.json`` and each record).
    embryos : int
        The row's length.

    Raises
    ------
    ConfigError
        When the directory cannot be written.
    """

    def __init__(self, out: str | Path, config: dict, embryos: int):
        self.out = Path(out)
        self.config = {k: _jsonable(v) for k, v in config.items()}
        self.embryos = int(embryos)
        self.files: list[str] = []
        self._keys: list[str] | None = None
        self._punctured = 0
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / CSV_FILE).unlink(missing_ok=True)
        except OSError as exc:
            raise ConfigError(f"--out = '{self.out}': cannot write there ({exc.strerror})") from None
        self._state(complete=False, stop_reason=None, summary=None)

    def add(self, row: dict, puncture: RigPuncture) -> None:
        """Embryo ``row["embryo"]``'s record, its CSV line (synced) and the row's progress."""
        i = int(row["embryo"])
        path = write_rig_record(puncture, self.out / f"rig_puncture_{i:03d}.h5", {**self.config, "embryo": i})
        csv_path = self.out / CSV_FILE
        if self._keys is None:
            self._keys = [k for k in row if not isinstance(row[k], (dict, list))]
        with open(csv_path, "a", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=self._keys, extrasaction="ignore", restval="")
            if f.tell() == 0:
                w.writeheader()
            w.writerow(row)
            f.flush()
            os.fsync(f.fileno())
        if str(csv_path) not in self.files:
            self.files.append(str(csv_path))
        self.files.append(str(path))
        self._punctured += 1
        self._state(complete=False, stop_reason=None, summary=None)

    def close(self, summary: dict) -> None:
        """The row's end: its summary and why it stopped, in ``row.json``."""
        self._state(complete=True, stop_reason=summary.get("stop_reason"), summary=summary)

    def abandon(self, reason: str) -> None:
        """The row ended by an error the row could not record as a stop: said in ``row.json``, left incomplete."""
        self._state(complete=False, stop_reason=reason, summary=None)

    def _state(self, *, complete: bool, stop_reason: str | None, summary: dict | None) -> None:
        state = {"config": self.config, "embryos": self.embryos, "punctured": self._punctured,
                 "next_embryo": self._punctured, "complete": complete, "stop_reason": stop_reason,
                 "summary": summary, "files": self.files}
        tmp = self.out / (ROW_FILE + ".tmp")
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(state, f, default=_jsonable, indent=1)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.out / ROW_FILE)


@contextmanager
def interrupt_after() -> Iterator[None]:
    """Hold a Ctrl-C (SIGINT) that arrives inside the block until the block ends, then raise it.

    An embryo's files are written whole or not begun.  Outside Python's main thread, where no
    signal handler can be set, the block runs as it is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt
