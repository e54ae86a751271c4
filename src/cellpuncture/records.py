"""HDF5 run records: signals with units, the full configuration, version and seed, flushed as they grow.

Layout::

    /attrs            package, version, seed, created, config (JSON)
    /signals/<name>   1-D float64, resizable, attribute ``unit``
    /signals/t        sample instants [s]

Each chunk appended is flushed to disk, so a run killed midway leaves a
readable file holding every chunk completed before.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .core.errors import ConfigError


class Recorder:
    """Append-as-you-go HDF5 writer for one run.

    Parameters
    ----------
    path : str or Path
        File to create (overwritten).
    names, units : sequence of str
        Signal names (``t`` is added first) and their units.
    config : dict
        JSON-serialisable configuration of the run.
    """

    def __init__(self, path: str | Path, names, units, config: dict):
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = h5py.File(self.path, "w")
        except OSError as exc:
            raise ConfigError(f"{self.path}: cannot create the record ({exc})") from None
        f = self._f
        f.attrs["package"] = "cellpuncture"
        f.attrs["version"] = __version__
        f.attrs["seed"] = int(config.get("seed", 0))
        f.attrs["created"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        f.attrs["config"] = json.dumps(config, default=jsonable)
        f.attrs["complete"] = False
        g = f.create_group("signals")
        self._ds = {}
        for name, unit in zip(("t",) + tuple(names), ("s",) + tuple(units)):
            ds = g.create_dataset(name, shape=(0,), maxshape=(None,), dtype="f8", chunks=(8192,))
            ds.attrs["unit"] = unit
            self._ds[name] = ds
        f.flush()

    def append(self, chunk: dict[str, np.ndarray]) -> None:
        """Append one chunk of samples (a dict with every signal) and flush."""
        for name, ds in self._ds.items():
            data = np.asarray(chunk[name], dtype=np.float64)
            n0 = ds.shape[0]
            ds.resize((n0 + data.size,))
            ds[n0:] = data
        self._f.flush()

    def close(self, *, summary: dict | None = None) -> None:
        """Mark the record complete (with an optional metrics summary) and close it."""
        if summary is not None:
            self._f.attrs["summary"] = json.dumps(summary, default=jsonable)
        self._f.attrs["complete"] = True
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._f.id.valid:
            self._f.close()


def read_record(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, str], dict]:
    """Read a record: signals, their units and the attributes (config decoded)."""
    with h5py.File(path, "r") as f:
        sig = {k: f["signals"][k][()] for k in f["signals"]}
        units = {k: f["signals"][k].attrs["unit"] for k in f["signals"]}
        attrs = {k: f.attrs[k] for k in f.attrs}
    attrs["config"] = json.loads(attrs["config"])
    return sig, units, attrs


def jsonable(o):
    """``json.dumps``' ``default``: NumPy arrays as lists, NumPy scalars as numbers, anything else as text."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)
