"""Running the console scripts in tests, and checking how they refuse a user's mistake.

The project's promise for every error a user can cause: exit code 2, one line on stderr
naming the file or option and the problem, no traceback, no partial output, nothing of
theirs created or changed. :func:`assert_refused` checks all of it against a
:func:`snapshot` of the folders taken before the command ran.
"""

from __future__ import annotations

import hashlib
import importlib
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from hitme.cli import run
from hitme.entry import TOOLS


@dataclass(frozen=True)
class CliResult:
    """What a command did: its exit code and what it printed."""

    code: int
    out: str
    err: str


def invoke(prog: str, argv: list[str], capsys) -> CliResult:
    """Run a console script in this process (fast) and capture its output."""
    cli = importlib.import_module(TOOLS[prog]).cli
    code = run(cli, prog, [str(a) for a in argv])
    out, err = capsys.readouterr()
    return CliResult(code, out, err)


def command(prog: str, argv: list[str]) -> list[str]:
    """The command line of an installed console script (for ``subprocess.Popen``)."""
    script = Path(sys.executable).with_name(prog)
    exe = [str(script)] if script.exists() else [sys.executable, "-c",
                                                 f"import {TOOLS[prog]} as m; m.main()"]
    return exe + [str(a) for a in argv]


def console(prog: str, argv: list[str], cwd: Path | None = None, timeout: float = 300,
            **popen) -> CliResult:
    """Run an installed console script in a child process (signals, disks, concurrency)."""
    popen.setdefault("capture_output", "stdout" not in popen and "stderr" not in popen)
    proc = subprocess.run(command(prog, argv), cwd=cwd, text=True, timeout=timeout, **popen)
    return CliResult(proc.returncode, proc.stdout, proc.stderr)


def snapshot(*folders: Path) -> dict[str, tuple[int, str]]:
    """Every file under ``folders`` with its size and SHA-256 (to detect any change)."""
    state: dict[str, tuple[int, str]] = {}
    for folder in folders:
        for root, dirs, files in os.walk(folder):
            for d in dirs:
                state[os.path.join(root, d) + os.sep] = (0, "dir")
            for f in files:
                p = os.path.join(root, f)
                data = Path(p).read_bytes()
                state[p] = (len(data), hashlib.sha256(data).hexdigest())
    return state


def assert_refused(result: CliResult, *names: str, before: dict | None = None,
                   folders: tuple[Path, ...] = ()) -> None:
    """Assert the project's refusal: exit 2, one stderr line naming ``names``, nothing written.

    Parameters
    ----------
    result : CliResult
        The command's outcome.
    *names : str
        Texts the error line must contain (the file or option, a word of the problem).
    before : dict, optional
        :func:`snapshot` of ``folders`` taken before the command; when given, no file may
        have been created, changed or removed.
    folders : tuple of Path
        The folders to compare against ``before``.
    """
    assert result.code == 2, f"exit {result.code}, stderr:\n{result.err}"
    assert "Traceback" not in result.err, result.err
    lines = [ln for ln in result.err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ": error:" in ln]
    assert len(errors) == 1, f"expected one error line, got:\n{result.err}"
    assert all(": warning:" in ln for ln in lines if ln not in errors), result.err
    for name in names:
        assert name in errors[0], f"{name!r} not in {errors[0]!r}"
    if before is not None:
        after = snapshot(*folders)
        assert after == before, (f"files changed: created {sorted(set(after) - set(before))}, "
                                 f"removed {sorted(set(before) - set(after))}, changed "
                                 f"{sorted(k for k in before if k in after and before[k] != after[k])}")


def assert_schema(name: str, doc) -> None:
    """Validate a ``--json`` document against the shipped JSON Schema ``name``
    (:func:`hitme.schemas.json_schema`), failing with the path and reason of the first errors."""
    import pytest

    jsonschema = pytest.importorskip("jsonschema")
    from hitme.schemas import json_schema

    validator = jsonschema.Draft202012Validator(json_schema(name))
    errors = sorted(validator.iter_errors(doc), key=lambda e: list(e.absolute_path))
    assert not errors, "\n".join(f"{name}: {list(e.absolute_path)}: {e.message[:200]}"
                                 for e in errors[:5])
