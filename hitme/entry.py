"""The console scripts' entry points (pyproject.toml's ``[project.scripts]``).

A tool's first half second is spent importing (click, numpy, OpenCV, its own modules); a
Ctrl+C there would end it with Python's KeyboardInterrupt traceback. Each entry point first
makes SIGINT and SIGTERM end the process quietly — ``prog: aborted`` on one line, exit
128 + the signal's number, as :func:`hitme.cli.run` does once the command runs — and only then
imports the tool. Nothing has been written that early, so there is nothing to clean up.
"""

from __future__ import annotations

import importlib
import os
import signal

TOOLS: dict[str, str] = {
    "grid": "grid.cli", "annotate": "annotate.cli", "estimate": "estimate.cli",
    "report": "reports.cli", "track": "track.cli", "avoid": "avoid.cli",
    "simulate": "simulate.cli", "campaign": "campaign.cli",
}
"""Console script -> the module whose ``cli`` (a click command) and ``main()`` it runs."""


def _quiet_exit(prog: str):
    def handler(signum: int, frame) -> None:
        try:
            os.write(2, f"{prog}: aborted\n".encode())
        except OSError:
            pass
        os._exit(128 + signum)

    return handler


BLAS_THREADS = {"OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""What the console scripts run numpy's and scipy's BLAS with, unless the environment says
otherwise (read once, when numpy is first imported). The tools' linear algebra is on small
matrices, a throw's Jacobian of a few hundred rows, where BLAS threads cost more to wake and
join than they save: ``annotate bounces`` on the hd benchmark took 10 % less CPU and 3 % less
wall time with one thread than with OpenBLAS's two (``benchmarks/bench_annotate.py --seeds 1-3
--blas-threads 2``; 12 % and 8 % in an interleaved scratch run). Dask's nanny starts its
workers the same way (distributed.yaml, ``nanny.pre-spawn-environ``)."""


def _start(prog: str) -> None:
    """Install the quiet handlers, set :data:`BLAS_THREADS`, import the tool, run its
    ``main()`` (which ends the process)."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _quiet_exit(prog))
    for name, value in BLAS_THREADS.items():
        os.environ.setdefault(name, value)
    importlib.import_module(TOOLS[prog]).main()


def grid() -> None:
    """``grid``."""
    _start("grid")


def annotate() -> None:
    """``annotate``."""
    _start("annotate")


def estimate() -> None:
    """``estimate``."""
    _start("estimate")


def report() -> None:
    """``report``."""
    _start("report")


def track() -> None:
    """``track``."""
    _start("track")


def avoid() -> None:
    """``avoid``."""
    _start("avoid")


def simulate() -> None:
    """``simulate``."""
    _start("simulate")


def campaign() -> None:
    """``campaign``."""
    _start("campaign")
