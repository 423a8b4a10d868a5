"""The output files of one command, written together or not at all.

Every tool writes its files through one :class:`Outputs` (docs/formats.md, "Outputs"):

- each output is declared before any work and checked then: not a folder, its folder exists
  (or is an output folder of the command), it does not exist unless ``--force``, and it is
  neither an input nor another output of the command (resolved paths and inodes compared,
  so symbolic and hard links are seen through) — ``--force`` or not;
- its content is staged in a temporary file beside it (``.<name>.<random>.tmp``), created at
  declaration, so an unwritable folder is refused before the work, not after;
- :meth:`Outputs.commit` publishes every staged file at the end: a new file by ``link()``,
  which fails when another process created the name meanwhile (the "exists" error, never a
  silent replacement), a ``--force`` replacement by ``rename()``; when one publication fails,
  the ones already made are undone;
- on any exception or signal before that, the staged files and the folders the command
  created are removed, and an ``OSError`` (no permission, read-only or full disk, file too
  large) becomes one :class:`~hitme.errors.OutputError` line naming the output.

SIGINT and SIGTERM reach the library as :class:`Interrupted` (see :func:`interrupts`); once
the outputs are published the command is done and a signal no longer undoes it.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import signal
import threading
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hitme.errors import InputError, OutputError, OverwriteError
from hitme.fileio import check_writable, temp_beside

#: errors of the file system a user can fix, turned into one line naming the path
USER_ERRNOS = frozenset({errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT,
                         errno.EFBIG, errno.EPIPE, errno.EIO, errno.ENAMETOOLONG})
#: ``link()`` is not supported here: publish by an exclusive create and a rename instead
_NO_LINK = frozenset({errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EMLINK, errno.EXDEV})


class Interrupted(BaseException):  # noqa: N818 (a signal, not an error)
    """SIGINT or SIGTERM arrived: unwinds the command like KeyboardInterrupt does.

    Not a KeyboardInterrupt, so click does not print its blank line before ``aborted``.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        """128 + the signal's number, as a shell reports a process ended by it."""
        return 128 + self.signum


@dataclass
class _Signals:
    """The process's signal state while a command runs (signals are per process)."""

    settled: bool = False  # the outputs are published: a signal no longer undoes them
    raised: bool = False
    signum: int = 0


_signals = _Signals()


def _on_signal(signum: int, frame: Any) -> None:
    if _signals.settled or _signals.raised:
        return  # published already, or unwinding: let the cleanup finish
    _signals.raised = True
    _signals.signum = signum
    raise Interrupted(signum)


@contextlib.contextmanager
def interrupts() -> Iterator[None]:
    """Within: SIGINT and SIGTERM raise :class:`Interrupted` (once; later ones are ignored
    so the cleanup they start can finish). A no-op outside the main thread.

    Any other exception that ends the block after a signal was raised is the signal's doing
    (an import that the signal broke off fails as ``ImportError: initialization failed``, a
    library may wrap it in its own error): it leaves as the :class:`Interrupted` it is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    _signals.settled = _signals.raised = False
    try:
        yield
    except Exception as exc:
        if _signals.raised and not isinstance(exc, Interrupted):
            raise Interrupted(_signals.signum) from exc
        raise
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        _signals.settled = _signals.raised = False


def _identity(path: Path) -> tuple[str, tuple[int, int] | None]:
    """A path's resolved name and, when it exists, its (device, inode)."""
    try:
        st = os.stat(path)
        ino = (st.st_dev, st.st_ino)
    except OSError:
        ino = None
    return str(path.resolve()), ino


def _same(a: tuple[str, tuple[int, int] | None], b: tuple[str, tuple[int, int] | None]) -> bool:
    return a[0] == b[0] or (a[1] is not None and a[1] == b[1])


@dataclass
class _Output:
    target: Path
    option: str
    temp: Path
    replace: bool
    staged: bool = False  # given content: published by commit (the others are dropped)


@dataclass
class Outputs:
    """A command's output files: declared and checked first, staged, published together.

    Parameters
    ----------
    force : bool
        ``--force``: existing outputs may be replaced (never an input, never twice).
    inputs : mapping of str to path-like, a list of them, or None
        The command's input files by option name (``None`` values are skipped); no output
        may be one of them.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> with Outputs(inputs={"VIDEO": d / "in.mp4"}) as out:
    ...     p = out.file(d / "a.csv", "-o")
    ...     out.write_text(p, "x\\n")
    >>> (d / "a.csv").read_text()
    'x\\n'
    """

    force: bool = False
    inputs: Mapping[str, Any] = field(default_factory=dict)
    _outputs: list[_Output] = field(default_factory=list, init=False)
    _folders: dict[Path, str] = field(default_factory=dict, init=False)
    _created: list[Path] = field(default_factory=list, init=False)
    _ids: list[tuple[tuple[str, tuple[int, int] | None], str]] = field(default_factory=list,
                                                                       init=False)
    _current: Path | None = field(default=None, init=False)
    _done: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        for option, paths in self.inputs.items():
            many = paths if isinstance(paths, list | tuple) else [paths]
            for path in many:
                if path is not None:
                    self._ids.append((_identity(Path(path)), option))

    # ------------------------------------------------------------------ declaring

    def _claim(self, path: Path, option: str) -> None:
        """Refuse ``path`` when it is an input or an output already declared."""
        ident = _identity(path)
        for other, name in self._ids:
            if _same(ident, other):
                what = "an input" if name in self.inputs else "another output"
                raise OutputError(f"is also {name} ({what} of this command): the outputs must "
                                  "differ from the inputs and from each other",
                                  f"{option} {path}")
        self._ids.append((ident, option))

    def claim(self, path: str | os.PathLike, option: str) -> Path:
        """Reserve a name the command writes by itself (a live log): checked for collisions
        only, neither staged nor published here."""
        p = Path(path)
        self._claim(p, option)
        return p

    def file(self, path: str | os.PathLike, option: str = "-o", *,
             replace: bool = False) -> Path:
        """Declare an output file and stage it; return its final path.

        ``replace`` allows an existing file without ``--force`` (``--merge`` rewrites it).

        Raises
        ------
        OverwriteError
            It exists and neither ``force`` nor ``replace``.
        OutputError
            It is an input or another output, or its folder cannot be written.
        InputError
            It is a folder, names one (a trailing ``/``), or its folder does not exist.
        """
        text = os.fspath(path)
        p = Path(path)
        if text.endswith(("/", os.sep)):
            raise InputError("names a folder; give a file name", f"{option} {text}")
        for f in self._folders:
            if _same(_identity(p), _identity(f)):
                raise OutputError(f"is also {self._folders[f]} (another output of this "
                                  "command): the outputs must differ from each other",
                                  f"{option} {p}")
        self._claim(p, option)
        check_writable(p, self.force or replace, folder_made=self._folder_option(p) is not None)
        with self._naming(p):
            self._make_folder(p.parent)
            tmp = temp_beside(p)
        self._outputs.append(_Output(p, option, tmp, replace))
        return p

    def folder(self, path: str | os.PathLike, option: str, *, names: tuple[str, ...] = (),
               empty: bool = False) -> Path:
        """Declare an output folder (created if missing; removed again on failure) and the
        files ``names`` the command writes in it; others may be staged later by name.

        ``empty``: a folder that exists must be empty unless ``--force``.
        """
        d = Path(path)
        if d.exists() and not d.is_dir():
            raise InputError("is a file, not a folder", f"{option} {d}")
        ours = {o.temp for o in self._outputs}
        if empty and d.is_dir() and not self.force and any(p not in ours for p in d.iterdir()):
            raise OverwriteError("folder is not empty (pass --force)", f"{option} {d}")
        ident = _identity(d)
        for out in self._outputs:
            if _same(ident, _identity(out.target)):
                raise OutputError(f"is also {out.option} (another output of this command)",
                                  f"{option} {d}")
        for other, name in self._ids:
            if name in self.inputs and _same(ident, other):
                raise OutputError(f"is also {name}, an input of this command", f"{option} {d}")
        with self._naming(d):
            self._make_folder(d)
        self._folders[d] = option
        for n in names:
            self.file(d / n, option)
        return d

    def _make_folder(self, d: Path) -> None:
        """Create ``d`` and its missing parents inside a declared output folder, recording
        them so a failure removes them again."""
        missing = []
        for p in (d, *d.parents):
            if p.exists():
                break
            missing.append(p)
        for p in reversed(missing):
            try:
                p.mkdir()
            except FileExistsError:
                continue  # another process made it: not ours to remove
            self._created.append(p)

    # ------------------------------------------------------------------ writing

    def stage(self, path: str | os.PathLike) -> Path:
        """The temporary file to write ``path``'s content into (declared now when it is in
        a declared folder)."""
        p = Path(path)
        for out in self._outputs:
            if out.target == p:
                out.staged = True
                self._current = p
                return out.temp
        option = self._folder_option(p)
        if option is None:
            raise ValueError(f"{p} is not a declared output")
        self.file(p, option)
        return self.stage(p)

    def _folder_option(self, p: Path) -> str | None:
        """The option of the declared output folder ``p`` lies in, if any."""
        return next((o for f, o in self._folders.items() if f in p.parents), None)

    def write_text(self, path: str | os.PathLike, text: str) -> None:
        """Stage ``text`` (UTF-8) as ``path``'s content."""
        self.stage(path).write_text(text, encoding="utf-8")

    def write_bytes(self, path: str | os.PathLike, data: bytes) -> None:
        """Stage ``data`` as ``path``'s content."""
        self.stage(path).write_bytes(data)

    @property
    def paths(self) -> list[Path]:
        """The declared output files, in order."""
        return [o.target for o in self._outputs]

    # ------------------------------------------------------------------ ending

    def commit(self) -> None:
        """Publish every staged file; all of them or, when one fails, none.

        A declared output never staged (a command that had nothing to write in it) is
        dropped, as are the folders created for nothing.
        """
        _signals.settled = True  # from here on a signal does not undo the command
        done: list[tuple[_Output, Path | None]] = []
        try:
            for out in self._outputs:
                if not out.staged:
                    continue
                with self._naming(out.target):
                    done.append((out, self._publish(out)))
        except BaseException:
            for out, backup in reversed(done):
                with contextlib.suppress(OSError):
                    if backup is not None:
                        os.replace(backup, out.target)
                    else:
                        os.unlink(out.target)
            _signals.settled = False
            self.discard()
            raise
        for _, backup in done:
            if backup is not None:
                with contextlib.suppress(OSError):
                    os.unlink(backup)
        self._outputs = [o for o in self._outputs if not o.staged]
        self.discard()  # the unstaged ones, and folders left empty

    def _publish(self, out: _Output) -> Path | None:
        """Move one staged file into place; return the backup of what it replaced."""
        if (self.force or out.replace) and os.path.lexists(out.target):
            backup = out.target.with_name(f".{out.target.name}.{secrets.token_hex(4)}.old")
            try:
                os.link(out.target, backup, follow_symlinks=False)
            except OSError as exc:
                if exc.errno not in _NO_LINK:
                    raise
                os.rename(out.target, backup)
            os.replace(out.temp, out.target)
            return backup
        try:
            os.link(out.temp, out.target, follow_symlinks=False)
        except FileExistsError:
            raise OverwriteError("exists (another run wrote it meanwhile); refusing to "
                                 "overwrite it (pass --force to replace it)",
                                 str(out.target)) from None
        except OSError as exc:
            if exc.errno not in _NO_LINK:
                raise
            try:
                os.close(os.open(out.target, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            except FileExistsError:
                raise OverwriteError("exists (another run wrote it meanwhile); refusing to "
                                     "overwrite it", str(out.target)) from None
            os.replace(out.temp, out.target)
            return None
        os.unlink(out.temp)
        return None

    def discard(self) -> None:
        """Remove every staged file and the folders this command created."""
        for out in self._outputs:
            with contextlib.suppress(OSError):
                os.unlink(out.temp)
        for d in reversed(self._created):
            with contextlib.suppress(OSError):
                d.rmdir()  # only when empty: never what another process put there
        self._outputs.clear()
        self._created.clear()
        self._done = True

    @contextlib.contextmanager
    def _naming(self, path: Path) -> Iterator[None]:
        """Turn a file system error while handling ``path`` into one line naming it."""
        try:
            yield
        except OSError as exc:
            if exc.errno not in USER_ERRNOS or isinstance(exc, BrokenPipeError):
                raise
            raise _output_error(exc, path) from None

    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, kind, exc, tb) -> bool:
        if exc is None:
            if not self._done:
                self.commit()
            return False
        mapped = self._map(exc) if isinstance(exc, OSError) else None
        if not self._done:
            self.discard()
        if mapped is not None:
            raise mapped from None
        return False

    def _map(self, exc: OSError) -> OutputError | None:
        """The one-line error of an OSError raised while writing, naming the output."""
        if exc.errno not in USER_ERRNOS or isinstance(exc, BrokenPipeError):
            return None
        name = os.fspath(exc.filename) if exc.filename is not None else None
        temps = {str(o.temp): o.target for o in self._outputs}
        if name is None:
            return _output_error(exc, self._current) if self._current is not None else None
        for tmp, target in temps.items():
            if name.startswith(tmp) or Path(name).name.startswith(f".{Path(tmp).name}."):
                return _output_error(exc, target)
        return None


def _output_error(exc: OSError, path: Path | None) -> OutputError:
    reason = exc.strerror or type(exc).__name__
    return OutputError(f"cannot write it ({reason})", str(path) if path is not None else None)
