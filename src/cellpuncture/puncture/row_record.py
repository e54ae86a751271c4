"""A row's files, written as the row goes: nothing a finished puncture recorded is lost to what comes after.

For a row of embryos on a rig (:func:`~cellpuncture.puncture.rig_campaign.row_on_rig`) in a
directory:

* ``rig_puncture_NNN.h5``: each embryo's record (:func:`~cellpuncture.puncture.rig_record.write_rig_record`),
  written the moment its puncture ends;
* ``embryos.csv``: one line per embryo (um, mN, s), appended, flushed and synced to the disk with it;
* ``row.json``: the row's configuration and progress (``punctured``, ``next_embryo``,
  ``complete``, ``stop_reason``; the summary once the row ends; ``format``, :data:`ROW_FORMAT`),
  replaced whole (a temporary file renamed over it) after each embryo, so a reader never sees half of
  it.

A row killed mid-way (power, a crash, a second Ctrl-C) leaves every embryo before the one under
way on the disk and ``row.json`` saying ``"complete": false`` with the last embryo written.
:meth:`RowRecorder.resume` goes on with such a row, or one that stopped at a fault, from its
first embryo without a CSV line (the line is written after the record, so a record without one
was cut short and is written again).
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
from ..records import jsonable
from .rig_loop import RigPuncture
from .rig_record import write_rig_record

ROW_FILE = "row.json"
CSV_FILE = "embryos.csv"
ROW_FORMAT = 2
"""``row.json``'s format: 2 records every option of ``rig puncture`` with its value, defaults too, so a
row resumed after a default changed is refused rather than going on with the new default; 1 (a
``row.json`` without ``format``, before 2026-12-24) recorded the options given or not at their default."""


def _as_json(config: dict) -> dict:
    """``config`` as ``row.json`` holds it (what a resumed row's options are compared with)."""
    return json.loads(json.dumps(config, default=jsonable))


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
        When the directory cannot be written, or holds a row that stopped before its end with an
        embryo punctured (which :meth:`resume` goes on with; a new row there would write over its
        CSV; one that punctured none has nothing to lose).
    """

    def __init__(self, out: str | Path, config: dict, embryos: int):
        self.out = Path(out)
        try:
            state = json.loads((self.out / ROW_FILE).read_text(encoding="utf-8"))
            done, left = int(state["punctured"]), int(state["embryos"]) - int(state["punctured"])
        except (OSError, ValueError, KeyError, TypeError):
            done = left = 0  # no row there, or not one this can go on with
        if done > 0 and left > 0:
            raise ConfigError(f"--out = '{self.out}' holds a row stopped at embryo {state['punctured']} of "
                              f"{state['embryos']} (valid: --resume to go on with it, or another --out)")
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / CSV_FILE).unlink(missing_ok=True)
        except OSError as exc:
            raise ConfigError(f"--out = '{self.out}': cannot write there ({exc.strerror})") from None
        self._start(_as_json(config), embryos, [], ROW_FORMAT)

    def _start(self, config: dict, embryos: int, lines: list[dict], fmt: int) -> None:
        """The recorder's state, a new row's or a resumed one's (its earlier lines; its format kept), and
        ``row.json``."""
        self.config, self.embryos, self.lines, self.format = config, int(embryos), lines, int(fmt)
        self._keys: list[str] | None = list(lines[0]) if lines else None
        self.files: list[str] = ([str(self.out / CSV_FILE)] if lines else []) + [
            str(self.out / f"rig_puncture_{int(r['embryo']):03d}.h5") for r in lines]
        self._state(complete=False, stop_reason=None, summary=None)

    @property
    def next_embryo(self) -> int:
        """The row's first embryo without its files (where a resumed row begins)."""
        return len(self.lines)

    @classmethod
    def resume(cls, out: str | Path, config: dict, embryos: int, legacy_config: dict | None = None) -> RowRecorder:
        """Go on with the row recorded in ``out``, begun with ``config`` and ``embryos``.

        ``legacy_config``: the same options as a format-1 ``row.json`` recorded them (see
        :data:`ROW_FORMAT`), compared instead of ``config`` with such a row (``None``: ``config``).

        Raises
        ------
        ConfigError
            Where ``out`` holds no row's state, the row was begun with other options (naming the
            first that differs, with the row's value) or another length, or every embryo of it has
            its files already.
        """
        path = Path(out) / ROW_FILE
        try:
            state = json.loads(path.read_text(encoding="utf-8"))
            recorded = state["config"]
            fmt = int(state.get("format", 1))
            lines = _read_lines(Path(out) / CSV_FILE)
        except FileNotFoundError as exc:
            raise ConfigError(f"--resume: {exc.filename} does not exist (valid: the --out of a row begun "
                              f"before)") from None
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"--resume: {path} is not a row's state ({type(exc).__name__}: {exc})") from None
        if not 1 <= fmt <= ROW_FORMAT:
            raise ConfigError(f"--resume: {path} has format {fmt}, which this version does not read (valid: 1 to "
                              f"{ROW_FORMAT}; a newer cellpuncture wrote it)")
        now = _as_json(config if fmt == ROW_FORMAT or legacy_config is None else legacy_config)
        for key, value in now.items():
            if recorded.get(key) != value:
                raise ConfigError(f"--resume: {key} = {value!r} is not the row's ({recorded.get(key)!r} in {path}; "
                                  f"valid: the options the row began with)")
        missing = [k for k in recorded if k not in now]  # options the row began with, not given now
        if missing:
            raise ConfigError(f"--resume: the row began with {missing[0]} = {recorded[missing[0]]!r} ({path}), not "
                              f"given now (valid: the options the row began with)")
        if state.get("embryos") != embryos:
            raise ConfigError(f"--resume: --embryos = {embryos} is not the row's ({state.get('embryos')!r} in "
                              f"{path}; valid: the options the row began with)")
        if len(lines) >= embryos:
            raise ConfigError(f"--resume: the row in {out} has every embryo's files ({len(lines)} of {embryos}; "
                              f"valid: a row that stopped before its end)")
        rec = cls.__new__(cls)  # not __init__: the row's files stay
        rec.out = Path(out)
        rec._start(recorded, embryos, lines, fmt)
        return rec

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
        self.lines.append(row)
        self._state(complete=False, stop_reason=None, summary=None)

    def close(self, summary: dict) -> None:
        """The row's end: its summary and why it stopped, in ``row.json``."""
        self._state(complete=True, stop_reason=summary.get("stop_reason"), summary=summary)

    def abandon(self, reason: str) -> None:
        """The row ended by an error the row could not record as a stop: said in ``row.json``, left incomplete."""
        self._state(complete=False, stop_reason=reason, summary=None)

    def _state(self, *, complete: bool, stop_reason: str | None, summary: dict | None) -> None:
        state = {"format": self.format, "config": self.config, "embryos": self.embryos, "punctured": len(self.lines),
                 "next_embryo": self.next_embryo, "complete": complete, "stop_reason": stop_reason,
                 "summary": summary, "files": self.files}
        tmp = self.out / (ROW_FILE + ".tmp")
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(state, f, default=jsonable, indent=1)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.out / ROW_FILE)


def _value(text: str) -> Any:
    """A CSV field as the line had it: None (empty), a bool, an int, a float, or the text."""
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _read_lines(path: Path) -> list[dict]:
    """The embryos' lines of a row's CSV (none where the row wrote none yet), numbered 0, 1, ... in order.

    A last line without its newline was cut short as it was written (the power, mid-line): it is
    dropped, and the file written again without it, so that the embryo is punctured again and its
    line appended whole.
    """
    if not path.exists():
        return []
    with open(path, newline="", encoding="utf-8") as f:  # the csv module's own line ends, kept
        text = f.read()
    if text and not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]
        with open(path, "w", newline="", encoding="utf-8") as f:
            f.write(text)
    lines = [{k: _value(v) for k, v in r.items()} for r in csv.DictReader(text.splitlines())]
    if [r.get("embryo") for r in lines] != list(range(len(lines))) or any(None in r for r in lines):
        raise ValueError(f"{path.name}: its embryos are not 0, 1, ... in order, each line whole")
    return lines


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
