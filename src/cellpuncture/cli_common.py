"""What the command-line modules share: the console and the two ways a command prints."""

from __future__ import annotations

import json
import sys

from rich.console import Console
from rich.markup import escape
from rich.table import Table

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
