"""The edge between a console script and the library.

Every stage's ``cli.py`` builds a :mod:`click` group and hands it to :func:`run`, which
enforces the project's conventions: results on stdout, diagnostics on stderr, exit 0 on
success and 2 on bad usage or bad input with exactly one line naming the argument or file,
never a traceback for a user's mistake.
"""

from __future__ import annotations

import functools
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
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
    from hitme.outputs import Interrupted, interrupts

    args = sys.argv[1:] if argv is None else argv
    apply_conventions(group)
    try:
        with interrupts():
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
    except Interrupted as exc:  # SIGINT or SIGTERM: the outputs were discarded on the way
        click.echo(f"{prog}: aborted", err=True)
        return exc.exit_code
    except HitmeError as exc:
        click.echo(f"{prog}: error: {_one_line(str(exc))}", err=True)
        return EXIT_USAGE
    except BrokenPipeError:
        return 0
    except OSError as exc:
        from hitme.outputs import USER_ERRNOS

        if exc.errno not in USER_ERRNOS:
            raise
        reason = exc.strerror or type(exc).__name__
        # an error without a file name outside the outputs (hitme.outputs names those) is
        # the one stream every command writes to
        line = f"{os.fspath(exc.filename)}: {reason}" if exc.filename is not None else \
            f"stdout: cannot write it ({reason})"
        click.echo(f"{prog}: error: {line}", err=True)
        return EXIT_USAGE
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
            sys.stderr.write(f"{prog}: error: stdout: cannot write it ({exc.strerror})\n")
        except (OSError, ValueError, AttributeError):
            pass
        code = code or EXIT_USAGE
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
    """One diagnostic line on stderr (none with ``-q``)."""
    if verbosity() >= 0:
        click.echo(f"{prog}: warning: {_one_line(message)}", err=True)


def detail(prog: str, message: str) -> None:
    """One extra diagnostic line on stderr, printed only with ``-v``."""
    if verbosity() > 0:
        click.echo(f"{prog}: {_one_line(message)}", err=True)


def progress(items: Iterable[T], total: int | None = None, desc: str = "") -> Iterator[T]:
    """Wrap an iterable in a progress bar shown only when stderr is a terminal and not ``-q``.

    Whether to show it is decided at the call (in the command's thread), not at the first item.
    """
    return progress_wrapper(desc)(items, total)


def progress_wrapper(desc: str = "", unit: str = "it"):
    """A ``wrap(items, total=None)`` that shows a progress bar as ``progress`` does.

    Decided now, in the command's thread: give it to library code that iterates in another
    thread (where the command's ``-q`` cannot be seen).
    """
    from tqdm import tqdm

    off = not sys.stderr.isatty() or verbosity() < 0

    def wrap(items: Iterable[T], total: int | None = None) -> Iterator[T]:
        return iter(tqdm(items, total=total or None, desc=desc, unit=unit, disable=off,
                         leave=False))

    return wrap


# --------------------------------------------------------------------------- conventions
# Every command of every console script gets the same -h/--help, --version, -q/--quiet and
# -v/--verbose, added by :func:`apply_conventions` (which :func:`run` calls), so that no
# stage repeats them and none can forget one.

HELP_OPTION_NAMES = ["-h", "--help"]
"""The help options of every command."""

_VERBOSITY = "hitme.verbosity"
"""Key of the verbosity in ``click.Context.meta`` (shared by a group and its subcommand)."""


def verbosity() -> int:
    """-1 with ``-q`` (no warnings, no progress bars), 1 with ``-v``, else 0.

    Read from the running command's context, so that nothing leaks from one in-process run
    to the next; 0 outside a command.
    """
    ctx = click.get_current_context(silent=True)
    return int(ctx.meta.get(_VERBOSITY, 0)) if ctx is not None else 0


def is_quiet() -> bool:
    """True with ``-q``/``--quiet``."""
    return verbosity() < 0


def _set_verbosity(level: int):
    def callback(ctx: click.Context, param: click.Parameter, value: bool) -> None:
        if not value or ctx.resilient_parsing:
            return
        current = ctx.meta.get(_VERBOSITY, 0)
        if current and current != level:
            raise click.UsageError("-q/--quiet and -v/--verbose exclude each other", ctx)
        ctx.meta[_VERBOSITY] = level

    return callback


def _print_version(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    if not value or ctx.resilient_parsing:
        return
    from hitme import __version__

    click.echo(f"{ctx.find_root().info_name} (hitme) {__version__}")
    ctx.exit(0)


def _convention_options() -> list[click.Option]:
    return [
        click.Option(["--version"], is_flag=True, expose_value=False, is_eager=True,
                     callback=_print_version, help="Show the version and exit."),
        click.Option(["-q", "--quiet"], is_flag=True, expose_value=False, is_eager=True,
                     callback=_set_verbosity(-1),
                     help="No warnings and no progress bars (errors are still printed)."),
        click.Option(["-v", "--verbose"], is_flag=True, expose_value=False, is_eager=True,
                     callback=_set_verbosity(1),
                     help="Extra diagnostics on stderr: every option's value and where it "
                          "came from, and the run time."),
    ]


def _with_details(callback):
    """Wrap a command's callback: with ``-v``, say the options' values first and the time last."""
    @functools.wraps(callback)
    def wrapped(*args, **kwargs):
        ctx = click.get_current_context()
        prog = ctx.command_path
        if verbosity() > 0:
            for name, value in ctx.params.items():
                source = ctx.get_parameter_source(name)
                where = source.name.lower().replace("_", " ") if source is not None else "?"
                detail(prog, f"{name} = {value!r} ({where})")
        start = time.perf_counter()
        try:
            return callback(*args, **kwargs)
        finally:
            detail(prog, f"done in {time.perf_counter() - start:.2f} s")

    return wrapped


def apply_conventions(command: click.Command) -> click.Command:
    """Give ``command`` and every subcommand -h/--help, --version, -q/--quiet, -v/--verbose.

    Idempotent; an option a command already has (by any of its names) is not added twice.
    """
    if getattr(command, "_hitme_conventions", False):
        return command
    command._hitme_conventions = True  # type: ignore[attr-defined]
    command.context_settings.setdefault("help_option_names", list(HELP_OPTION_NAMES))
    taken = {o for p in command.params for o in (*p.opts, *p.secondary_opts)}
    for option in _convention_options():
        if not taken & set(option.opts):
            command.params.append(option)
    if command.callback is not None and not isinstance(command, click.Group):
        command.callback = _with_details(command.callback)
    if isinstance(command, click.Group):
        for sub in command.commands.values():
            apply_conventions(sub)
    return command


class RenamedOption(click.Option):
    """An option under a new name that still takes its old one, hidden, for one version.

    The old name is not shown in ``--help``; using it prints one warning line naming the new
    one. Giving both is a usage error. Declare with ``cls=RenamedOption, old="--old-name"``.
    """

    def __init__(self, *args: Any, old: str | Sequence[str], **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.old_names: tuple[str, ...] = (old,) if isinstance(old, str) else tuple(old)

    @property
    def _old_dest(self) -> str:
        return f"{self.name}__renamed"

    def add_to_parser(self, parser: Any, ctx: click.Context) -> None:
        super().add_to_parser(parser, ctx)
        if self.is_flag:
            parser.add_option(obj=self, opts=list(self.old_names), dest=self._old_dest,
                              action="store_const", const=True)
        else:
            parser.add_option(obj=self, opts=list(self.old_names), dest=self._old_dest,
                              action="append" if self.multiple else "store", nargs=self.nargs)

    def handle_parse_result(self, ctx: click.Context, opts: Any, args: list[str]) -> Any:
        if self._old_dest in opts:
            opts = dict(opts)
            value = opts.pop(self._old_dest)
            new, old = self.opts[0], "/".join(self.old_names)
            if self.name in opts:
                raise click.UsageError(f"give {new} or its old name {old}, not both", ctx)
            opts[self.name] = value
            warn(ctx.command_path, f"{old} is deprecated: it is now {new} (the old name goes "
                 "in the next version)")
        return super().handle_parse_result(ctx, opts, args)


def to_stdout(output: Any, as_json: bool = False) -> bool:
    """Whether ``-o`` names standard output (``-o -``); refused beside ``--json`` (one stdout).

    A command that allows it does not declare ``-`` in its :class:`hitme.outputs.Outputs`,
    writes the file to ``-`` (:func:`hitme.fileio.atomic_path`) once its other outputs are
    published, and prints no human summary on stdout when this is true (the file is the
    output).
    """
    if str(output) != "-":
        return False
    if as_json:
        raise click.UsageError("-o - and --json both write to standard output: choose one")
    return True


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


def readout_option(ctx: click.Context | None, param: click.Parameter | None,
                   value: float | None, frame_interval_s: float | None = None) -> float | None:
    """A ``--readout`` seconds value checked by :func:`hitme.camera.check_readout_s` (finite,
    >= 0 and, given ``frame_interval_s``, at most one frame), as a click callback: a bad one
    is a one-line usage error naming the option."""
    from hitme.camera import READOUT_KEY, check_readout_s

    if value is None:
        return None
    try:
        return check_readout_s(value, frame_interval_s)
    except ValueError as exc:
        raise click.BadParameter(str(exc).replace(f"{READOUT_KEY} ", ""),
                                 ctx=ctx, param=param, param_hint="--readout") from None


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
