"""Run a hitme console script in-process from a benchmark: its standard output, or exit."""

from __future__ import annotations

import contextlib
import importlib
import io
import sys


def run_tool(module: str, argv: list) -> str:
    """Run the click group of ``module`` (``"annotate.cli"``) with ``argv`` (converted to
    text); return what it printed; end the benchmark with the command line if it failed."""
    from hitme.cli import run

    cli = importlib.import_module(module).cli
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = run(cli, module.split(".")[0], [str(a) for a in argv])
    if code != 0:
        sys.exit(f"{module} {' '.join(map(str, argv))} failed ({code})")
    return out.getvalue()
