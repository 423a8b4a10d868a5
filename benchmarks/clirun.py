"""Helpers of the benchmarks: a hitme console script run in-process, a list of seeds."""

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


def seed_list(text: str) -> list[int]:
    """``"10"`` (seeds 1 to 10), ``"3-7"`` (3 to 7) or ``"1,4,9"``."""
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    if "," in text:
        return [int(s) for s in text.split(",")]
    return list(range(1, int(text) + 1))
