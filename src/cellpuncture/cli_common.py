"""What the command-line modules share: the console, the two ways a command prints, and the
``--seed`` and ``--out`` options, checked as they are parsed (before any work)."""

from __future__ import annotations

import json
import sys
from typing import Any, Optional

import typer

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from .core.errors import check_seed
from .core.files import writable_dir, writable_file

console = Console()


def print_json(obj: dict) -> None:
    """One JSON object on a line of its own (standard output)."""
    sys.stdout.write(json.dumps(obj) + "\n")


def print_figures(title: str, figures: dict, skip: tuple[str, ...] = ()) -> None:
    """A two-column table of a summary's figures (floats to 4 significant digits, None as "-")."""
    t = Table(title=title)
    t.add_column("figure")
    t.add_column("value", justify="right")
    for k, v in figures.items():
        if k in skip:
            continue
        t.add_row(escape(k), "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else escape(str(v))))
    console.print(t)


def _seed(value: int) -> int:
    return check_seed(value, "--seed")


def _out_dir(value: Optional[str]) -> Optional[str]:
    if value is not None:
        writable_dir(value, "--out")
    return value


def _out_file(value: Optional[str]) -> Optional[str]:
    if value is not None:
        writable_file(value, "--out")
    return value


def seed_option(help: str) -> Any:
    """``--seed`` (default 0): a whole number >= 0, refused in one line as it is parsed."""
    return typer.Option(0, "--seed", help=help, callback=_seed)


def out_dir_option(help: str, default: Optional[str] = None) -> Any:
    """``--out DIR``: created and checked writable as it is parsed, so that a run's results are
    never computed and then lost to an unwritable directory."""
    return typer.Option(default, "--out", help=help, callback=_out_dir)


def out_file_option(help: str) -> Any:
    """``--out FILE`` (required): its directory created and checked writable as it is parsed."""
    return typer.Option(..., "--out", help=help, callback=_out_file)
