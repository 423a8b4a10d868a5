"""hitme stage: estimate — ballistic ground truth with error bars from bounces (paper §3.1-3.2).

The modules follow the pipeline (``docs/estimate.md`` has the details):

- :mod:`estimate.flights`: read and validate ``bounces.csv``; the :class:`~estimate.flights.Flight`
  between consecutive bounces of a throw, with plausibility checks.
- :mod:`estimate.propagation`: the exact Jacobian of eq. 10 and x(t), joint covariances with
  shared bounces, and the Monte Carlo comparison.
- :mod:`estimate.drag`: the optional quadratic-drag flight (shooting) and the drag fit.
- :mod:`estimate.truth`: sampling the truth at given times or a fixed rate, eq. 12 bounds,
  :func:`~estimate.truth.sample_truth` and :func:`~estimate.truth.estimate_truth`.
- :mod:`estimate.formats`: ``truth.csv`` and TUM output.
- :mod:`estimate.cli`: the ``estimate`` console script.
"""
