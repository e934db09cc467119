"""Results: what a run leaves on disk.

* :mod:`.recording` -- run folders, the time series (CSV, Parquet), ``status.json``/``metadata.json``
  written atomically, partial-series recovery;
* :mod:`.metrics` -- per vehicle and channel: settling, steady errors, peaks, envelope counts
  (``metrics.csv``/``.json``);
* :mod:`.plots` -- the figures (no computation that metrics does not already do);
* :mod:`.runlock` -- a run folder's exclusive lock; :mod:`.runfolder` -- its final status on every
  exit path, also on a full disk (issue 13).

* :mod:`.online_metrics` -- the metrics at every macro step (an observer of the master, duck-typed
  to the execution.observers interface);
* :mod:`.figures` -- the figures of a prescribed-performance paper (envelope on a log axis,
  formation frame, distances, shapes, animation), saved by :mod:`.plots`.

May import: errors, defaults, floor_model; numpy, matplotlib. Never setup internals, execution or
campaigns.
"""
