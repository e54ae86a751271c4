"""User files: reading text and CSV columns, and checking where outputs go, with one-line errors
that name the file (and the line, or the option)."""

from __future__ import annotations

import csv
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import ConfigError


def read_text(path: str | Path) -> str:
    """The file's text (UTF-8).

    Raises
    ------
    ConfigError
        If it cannot be read or is not UTF-8 text.
    """
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a UTF-8 text file") from None


def read_csv_columns(path: str | Path, columns: tuple[str, ...], *, min_rows: int = 0) -> np.ndarray:
    """The named columns of a CSV file with a header row, as floats, one row per data line.

    Blank lines are skipped; other columns are ignored.

    Raises
    ------
    ConfigError
        One line naming the problem: unreadable file, empty file, a missing
        column, fewer than ``min_rows`` data rows, a non-number, NaN or an infinity.
    """
    p = Path(path)
    expected = ",".join(columns)
    rows = list(csv.reader(line for line in read_text(p).splitlines() if line.strip()))
    if not rows:
        raise ConfigError(f"{p}: empty file (expected a header {expected!r})")
    header = [h.strip() for h in rows[0]]
    for col in columns:
        if col not in header:
            raise ConfigError(f"{p}: missing column {col!r} (header is {','.join(header)!r}; "
                              f"expected {expected!r})")
    idx = [header.index(c) for c in columns]
    data = rows[1:]
    if len(data) < min_rows:
        raise ConfigError(f"{p}: {len(data)} data rows; at least {min_rows} are needed")
    arr = np.empty((len(data), len(columns)))
    for n, row in enumerate(data, start=2):
        try:
            arr[n - 2] = [float(row[i]) for i in idx]
        except (ValueError, IndexError):
            raise ConfigError(f"{p}: line {n}: not a number in columns {', '.join(columns)}: "
                              f"{','.join(row)!r}") from None
        if not all(math.isfinite(v) for v in arr[n - 2]):
            raise ConfigError(f"{p}: line {n}: NaN or infinite value: {','.join(row)!r}")
    return arr


def writable_dir(path: str | Path, field: str = "--out") -> Path:
    """Create the output directory ``path`` (and its parents) and check that files can be written
    in it; call it before the work whose results go there, so that none is computed and then lost.

    Parameters
    ----------
    path : str or Path
        The directory.
    field : str
        The option or field that named it, for the error.

    Returns
    -------
    Path
        The directory.

    Raises
    ------
    ConfigError
        If it cannot be created, is a file, or cannot be written in, with the system's reason.
    """
    p = Path(path)
    _probe(p, field, p)
    return p


def writable_file(path: str | Path, field: str = "--out") -> Path:
    """Check that the output file ``path`` can be written (creating its directory), before the work.

    Parameters
    ----------
    path : str or Path
        The file; an existing file is overwritten later, by the writer.
    field : str
        The option or field that named it, for the error.

    Returns
    -------
    Path
        The file.

    Raises
    ------
    ConfigError
        If it is a directory, a read-only file, or its directory cannot be created or written in.
    """
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{field} = '{p}' is a directory (valid: a file to write)")
    _probe(p.parent, field, p)
    if p.exists() and not os.access(p, os.W_OK):
        raise ConfigError(f"{field} = '{p}': cannot write there (the file is read-only)")
    return p


def _probe(d: Path, field: str, shown: Path) -> None:
    """Create the directory ``d`` and write (and remove) a scratch file in it; ``shown`` is the path
    the error names."""
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=d):
            pass
    except FileExistsError:
        what = "is a file" if d == shown else f"is under a file, '{d}'"
        raise ConfigError(f"{field} = '{shown}' {what} (valid: a directory, existing or not)") from None
    except OSError as exc:
        raise ConfigError(f"{field} = '{shown}': cannot write there ({exc.strerror or exc})") from None
