"""The edge between a console script and the library.

Every stage's ``cli.py`` builds a :mod:`click` group and hands it to :func:`run`, which
enforces the project's conventions: results on stdout, diagnostics on stderr, exit 0 on
success and 2 on bad usage or bad input with exactly one line naming the argument or file,
never a traceback for a user's mistake.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

import click
import numpy as np

from hitme.errors import HitmeError

T = TypeVar("T")

EXIT_USAGE = 2

# click 8.2 renamed NoArgsIsHelp; accept either so any click >= 8.1 works.
_NO_ARGS_IS_HELP: type[Exception] = getattr(
    click.exceptions, "NoArgsIsHelpError", getattr(click.exceptions, "NoArgsIsHelp", click.UsageError)
)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def run(group: click.Command, prog: str, argv: list[str] | None = None) -> int:
    """Run a click command with the project's error conventions.

    Parameters
    ----------
    group : click.Command
        The stage's command or group.
    prog : str
        The console script's name, used as the prefix of error lines.
    argv : list of str, optional
        Arguments; ``sys.argv[1:]`` when omitted.

    Returns
    -------
    int
        The exit code (0, or 2 for a user error).
    """
    args = sys.argv[1:] if argv is None else argv
    try:
        rv = group.main(args=args, prog_name=prog, standalone_mode=False)
    except _NO_ARGS_IS_HELP as exc:
        click.echo(exc.ctx.get_help() if exc.ctx else str(exc), err=True)
        return EXIT_USAGE
    except click.UsageError as exc:
        cmd = exc.ctx.command_path if exc.ctx is not None else prog
        click.echo(f"{cmd}: error: {_one_line(exc.format_message())}", err=True)
        return EXIT_USAGE
    except click.exceptions.Exit as exc:
        return int(exc.exit_code)
    except click.Abort:
        click.echo(f"{prog}: aborted", err=True)
        return 130
    except HitmeError as exc:
        click.echo(f"{prog}: error: {_one_line(str(exc))}", err=True)
        return EXIT_USAGE
    except BrokenPipeError:
        return 0
    return int(rv) if isinstance(rv, int) else 0


def main_exit(group: click.Command, prog: str) -> None:
    """A console script's entry point: :func:`run`, flush the output, end the process.

    The process ends with ``os._exit`` once stdout and stderr are flushed and every output
    file is closed (writes are atomic and complete before a command returns), skipping the
    interpreter's teardown of pandas, scipy, OpenCV and FFmpeg: about 0.15 s of a short
    command's run, and nothing of the user's depends on it. An unexpected exception still
    ends the normal way, with its traceback.
    """
    code = run(group, prog)
    try:
        if sys.stdout is not None:
            sys.stdout.flush()
    except (BrokenPipeError, ValueError):
        pass  # a reader that stopped early (| head), or a stream already closed
    except OSError as exc:  # the output did not get written (a full disk): say so
        try:
            sys.stderr.write(f"{prog}: error: cannot write the output ({exc.strerror})\n")
        except (OSError, ValueError, AttributeError):
            pass
        code = code or 1
    try:
        if sys.stderr is not None:
            sys.stderr.flush()
    except (OSError, ValueError):
        pass
    os._exit(code)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def dumps_json(payload: Any) -> str:
    """Serialise results to JSON: numpy values become Python ones, NaN and inf become null."""
    return json.dumps(_jsonable(payload), indent=2, sort_keys=False)


def echo_json(payload: Any) -> None:
    """Print ``payload`` as JSON on stdout."""
    click.echo(dumps_json(payload))


def warn(prog: str, message: str) -> None:
    """One diagnostic line on stderr."""
    click.echo(f"{prog}: warning: {_one_line(message)}", err=True)


def progress(items: Iterable[T], total: int | None = None, desc: str = "") -> Iterator[T]:
    """Wrap an iterable in a progress bar shown only when stderr is a terminal."""
    from tqdm import tqdm

    yield from tqdm(items, total=total, desc=desc, disable=not sys.stderr.isatty(), leave=False)


class PositiveFloat(click.ParamType):
    """A float strictly greater than zero (or at least zero with ``allow_zero``)."""

    name = "positive float"

    def __init__(self, allow_zero: bool = False) -> None:
        self.allow_zero = allow_zero

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None):
        try:
            x = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not math.isfinite(x) or x < 0 or (x == 0 and not self.allow_zero):
            bound = ">= 0" if self.allow_zero else "> 0"
            self.fail(f"{value!r} must be a finite number {bound}", param, ctx)
        return x


class PositiveInt(click.ParamType):
    """An integer >= ``minimum``."""

    name = "integer"

    def __init__(self, minimum: int = 1) -> None:
        self.minimum = minimum

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None):
        try:
            x = int(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a whole number", param, ctx)
        if x < self.minimum:
            self.fail(f"{value!r} must be >= {self.minimum}", param, ctx)
        return x


class FiniteFloat(click.ParamType):
    """Any finite float (NaN and inf are refused with the option's name)."""

    name = "float"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None):
        try:
            x = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not math.isfinite(x):
            self.fail(f"{value!r} must be a finite number", param, ctx)
        return x


FINITE = FiniteFloat()
POSITIVE = PositiveFloat()
NONNEGATIVE = PositiveFloat(allow_zero=True)


def default_sigma_options(command: Callable) -> Callable:
    """``--default-sigma-mm`` and ``--default-sigma-ms``: the error bars of a hand-clicked
    ``bounces.csv`` without sigma columns (:func:`hitme.tables.with_default_sigmas`), for every
    command that reads bounces. Pass the values through :func:`default_sigmas`."""
    command = click.option(
        "--default-sigma-ms", type=POSITIVE, default=None, metavar="MS",
        help="For a bounces.csv without sigma_t_s (a hand-clicked list): every bounce time's "
             "1-sigma, milliseconds (its rows become source=manual).")(command)
    return click.option(
        "--default-sigma-mm", type=POSITIVE, default=None, metavar="MM",
        help="For a bounces.csv without sigma_x_m, sigma_y_m (a hand-clicked list): every "
             "floor point's 1-sigma, millimetres (its rows become source=manual).")(command)


def default_sigmas(sigma_mm: float | None, sigma_ms: float | None) -> dict[str, float | None]:
    """The keyword arguments of :func:`hitme.tables.load_bounces` for the two options (SI)."""
    return {"default_sigma_m": None if sigma_mm is None else 1e-3 * sigma_mm,
            "default_sigma_s": None if sigma_ms is None else 1e-3 * sigma_ms}
