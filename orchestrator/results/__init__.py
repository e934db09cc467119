"""Results: what a run leaves on disk.

* :mod:`.recording` -- run folders, the time series (CSV, Parquet), ``status.json``/``metadata.json``
  written atomically, partial-series recovery;
* :mod:`.metrics` -- per vehicle and channel: settling, steady errors, peaks, envelope counts
  (``metrics.csv``/``.json``);
* :mod:`.plots` -- the figures (no computation that metrics does not already do);
* :mod:`.runlock` -- a run folder's exclusive lock; :mod:`.runfolder` -- its final status on every
  exit path, also on a full disk (issue 13).

May import: errors, defaults; numpy, matplotlib. Never setup internals, execution or campaigns.
"""
