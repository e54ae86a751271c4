"""What the command-line modules share: the console, the two ways a command prints, and the
``--seed`` and ``--out`` options, checked as they are parsed (before any work)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any, Optional

import typer

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from .core.errors import ConfigError, check_seed
from .core.files import writable_dir, writable_file

console = Console()


def command_group(help: str) -> typer.Typer:
    """A group of commands (``reproduce``, ``rig``, ...). Its help, like every command's, is plain text
    (``rich_markup_mode=None``): a unit in brackets (``[s]``, ``[um]``) or a rig file's ``[stage]`` is
    printed as written, where Rich markup would have taken ``[s]`` for strikethrough and dropped the rest."""
    return typer.Typer(no_args_is_help=True, rich_markup_mode=None, help=help)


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
        t.add_row(escape(k), format_value(v))
    console.print(t)


def format_value(v: Any) -> str:
    """A figure for a table: a float to 4 significant digits, an interval as ``low..high``, None as "-"."""
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, float) for x in v):
        return f"{v[0]:.4g}..{v[1]:.4g}"
    return escape(str(v))


def _seed(value: int) -> int:
    return check_seed(value, "--seed")


class CreatedDirs:
    """The directories an ``--out`` option created as it was parsed, so that a command refused
    afterwards (bad input, exit 2) leaves none of them behind empty."""

    def __init__(self) -> None:
        self.chains: list[tuple[Path, Path]] = []  # (the deepest, the topmost created)

    def before(self, directory: Path) -> None:
        """Note which of ``directory`` and its parents do not exist yet (call before creating it)."""
        top = None
        d = directory.absolute()
        while not d.exists() and d != d.parent:
            top, d = d, d.parent
        if top is not None:
            self.chains.append((directory.absolute(), top))

    def discard_empty(self) -> None:
        """Remove the directories created since the last call, deepest first, while they are empty."""
        for deepest, top in reversed(self.chains):
            d = deepest
            while True:
                try:
                    os.rmdir(d)
                except OSError:  # not empty (a result was written), or gone
                    break
                if d == top:
                    break
                d = d.parent
        self.chains.clear()


created_dirs = CreatedDirs()
"""What this process's ``--out`` options created (the CLI's :func:`~cellpuncture.cli.main` discards
them when the command is refused)."""


def _out_dir(value: Optional[str]) -> Optional[str]:
    if value is not None:
        created_dirs.before(Path(value))
        writable_dir(value, "--out")
    return value


def _out_file(value: Optional[str]) -> Optional[str]:
    if value is not None:
        created_dirs.before(Path(value).parent)
        writable_file(value, "--out")
    return value


def seed_option(help: str) -> Any:
    """``--seed`` (default 0): a whole number >= 0, refused in one line as it is parsed."""
    return typer.Option(0, "--seed", help=help, callback=_seed)


def _pitch_mm(value: float) -> float:
    from .plant.contact import MAX_PITCH_M  # (check_pitch's range, in the option's unit)

    if not 0.0 < value <= MAX_PITCH_M * 1e3:
        raise ConfigError(f"--pitch-mm = {value!r} is out of range (valid: 0 < value <= {MAX_PITCH_M * 1e3:g} mm)")
    return value


def pitch_mm_option(help: str) -> Any:
    """``--pitch-mm`` (default 1.5 mm): between two embryos of a row, refused in one line
    as it is parsed."""
    return typer.Option(1.5, "--pitch-mm", help=help, callback=_pitch_mm)


def setting_options() -> dict[str, Any]:
    """The supervisor's settings a row's command sets (:data:`~cellpuncture.puncture.options.OPTIONS`: the
    four trip limits, the target depth, the approach speed) as options, each ``None`` unless given, keyed
    by the command's parameter name; :func:`~cellpuncture.puncture.options.options_si` takes them to SI."""
    from .puncture.options import OPTIONS

    return {t.key: typer.Option(None, t.option, help=t.help) for t in OPTIONS}


def rule_options() -> dict[str, Any]:
    """Two of the supervisor's rules a row's command may change (``puncture`` and ``rig puncture``
    alike): ``--idle-reference`` (:attr:`~cellpuncture.puncture.supervisor.PunctureSettings.idle_reference`)
    and ``--drop-gate/--no-drop-gate`` (:attr:`~cellpuncture.puncture.supervisor.PunctureSettings.drop_gate`),
    keyed by the command's parameter name."""
    return {"idle_reference": typer.Option("never-ahead", "--idle-reference",
                                           help="While the force law alone has the command, the idle position "
                                                "law's reference: never-ahead (the approach, held back to the "
                                                "stage wherever it would run ahead) | approach (run on) | stage "
                                                "(followed); README."),
            "drop_gate": typer.Option(True, "--drop-gate/--no-drop-gate",
                                      help="A fall of the force that the stage's retreat since the force's "
                                           "peak explains (an elastic pull-back, through the sensor's flexure) "
                                           "is no tear; --no-drop-gate: the book's rule on the force alone.")}


def survival_options() -> dict[str, Any]:
    """A lab's survival criterion (``puncture`` and ``rig puncture`` alike;
    :class:`~cellpuncture.puncture.measure.SurvivalCriterion`), keyed by the command's parameter name [um]."""
    return {"survival_deformation_um": typer.Option(
                None, "--survival-deformation-um", help="Survival: the most the chorion may deform at the tear "
                                                         "[um] (default 45, ours; README)."),
            "survival_tip_um": typer.Option(
                None, "--survival-tip-um", help="Survival: the most the needle's tip may go past the target [um] "
                                                 "(default 5, ours; README).")}


def out_dir_option(help: str, default: Optional[str] = None) -> Any:
    """``--out DIR``: created and checked writable as it is parsed, so that a run's results are
    never computed and then lost to an unwritable directory."""
    return typer.Option(default, "--out", help=help, callback=_out_dir)


def out_file_option(help: str, required: bool = True) -> Any:
    """``--out FILE`` (required, unless ``required`` is False): its directory created and checked writable
    as it is parsed."""
    return typer.Option(... if required else None, "--out", help=help, callback=_out_file)
