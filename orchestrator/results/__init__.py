"""Results: what a run leaves on disk.

* :mod:`.recording` -- run folders, the time series (CSV, Parquet), ``status.json``/``metadata.json``
  written atomically, partial-series recovery;
* :mod:`.metrics` -- per vehicle and channel: settling, steady errors, peaks, envelope counts
  (``metrics.csv``/``.json``);
* :mod:`.plots` -- the figures (no computation that metrics does not already do).

May import: errors, defaults; numpy, matplotlib. Never setup internals, execution or campaigns.
"""
