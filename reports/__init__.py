"""hitme stage: reports — score tracker runs against the truth (paper Table 4).

The pipeline of ``report compare``, one module per step:

- :mod:`reports.runs`        read and validate ``run.csv``; the backward Euler velocity (§4.2);
- :mod:`reports.geometry`    the robot camera's pose P -> G, given (degrees) or fitted;
- :mod:`reports.association` the truth at every tracker timestamp, and the clock offset;
- :mod:`reports.metrics`     Table 4 and the reviewer's statistics, throw-bootstrap CIs;
- :mod:`reports.tables`, :mod:`reports.figures`, :mod:`reports.pdf`  the outputs;
- :mod:`reports.compare`     the library entry (:func:`~reports.compare.compare`);
- :mod:`reports.cli`         the ``report`` console script;
- :mod:`reports.synthetic`   known-truth experiments for tests, benchmarks and docs.
"""
