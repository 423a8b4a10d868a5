"""The pipeline's three tables, read, validated and written in one place.

Each file kind has one loader that validates once and returns a frozen dataclass, and one
writer; every stage uses these, none parses the files itself. Problems raise the file's
error of :mod:`hitme.errors` (a :class:`~hitme.errors.TableError`, so an ``InputError``) with
one line naming the file, which each stage's console edge prints before exiting with code 2.

- ``bounces.csv``: :func:`load_bounces` (:func:`validate_bounces` for a table in memory)
  returns a :class:`BounceTable`; :func:`save_bounces` writes one.
- ``truth.csv``: :func:`load_truth` (:func:`validate_truth`) returns a :class:`TruthTable`;
  :func:`save_truth` writes CSV or TUM (:class:`TruthFormat`).
- ``run.csv``: :func:`load_run` returns a :class:`RunTable` (:class:`LengthUnit` for
  ``--units``), :func:`load_run_times` only its timestamps (:class:`RunTimes`);
  :func:`save_run` writes one.

The modules: :mod:`hitme.tables.bounces`, :mod:`hitme.tables.truth`, :mod:`hitme.tables.run`.
"""

from hitme.tables.bounces import (
    BOUNCE_REQUIRED,
    EVENTS,
    KEPT_ROW,
    BouncesText,
    BounceTable,
    as_bounce_table,
    bounce_covariance,
    bounces_csv_text,
    fail_or_warn,
    load_bounces,
    read_bounces_text,
    save_bounces,
    shared_time_sigma,
    validate_bounces,
    with_default_sigmas,
)
from hitme.tables.run import (
    LengthUnit,
    RunTable,
    RunTimes,
    load_run,
    load_run_times,
    save_run,
)
from hitme.tables.truth import (
    TruthFormat,
    TruthTable,
    load_truth,
    save_truth,
    truth_to_tum,
    validate_truth,
)

__all__ = [
    "BOUNCE_REQUIRED", "EVENTS", "KEPT_ROW", "BounceTable", "BouncesText", "LengthUnit",
    "RunTable", "RunTimes", "TruthFormat", "TruthTable", "as_bounce_table", "bounce_covariance",
    "shared_time_sigma",
    "bounces_csv_text", "fail_or_warn", "load_bounces", "load_run", "load_run_times",
    "load_truth", "read_bounces_text", "save_bounces", "save_run", "save_truth", "truth_to_tum",
    "validate_bounces", "validate_truth", "with_default_sigmas",
]
