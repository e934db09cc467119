"""Execution phase: running a checked system.

* :mod:`.heartbeat` -- what the master is doing now (shared with a supervisor);
* :mod:`.slots` -- one FMU instance at run time (extraction cache, callbacks, prebuilt calls);
  :mod:`.fmu_slaves` -- fmpy's FMU2Slave with its function table's signatures read once;
* :mod:`.algorithms` -- :class:`~.algorithms.GaussSeidel`, :class:`~.algorithms.Jacobi`;
  :mod:`.fastloop` -- the same macro step compiled per system;
  :mod:`.cloop` -- the whole loop in C (cloop.c; ``simulation.master``), the default when it
  supports the system;
* :mod:`.observers` -- observers of a run (progress bar; progress lines without a terminal);
* :mod:`.messagelog` -- ``fmu_messages.log``, capped;
* :mod:`.master` -- :class:`~.master.Master`: instantiate, initialize, step, stop cleanly;
* :mod:`.run` -- one run end to end (run folder, metadata, status.json, results hooks);
  :mod:`.result` -- :class:`~.result.RunResult`; :mod:`.versions` -- the package versions of
  the run metadata (remembered across runs);
* :mod:`.supervisor` -- the worker process and its supervisor (crash, hang, timeout).

May import: errors, defaults, limits, scratch, setup, results (recording; metrics and plots as hooks), fmus
(platforms and sources: the compiler and build folder of cloop.c; stamps: cheap stale checks);
never campaigns, interop or the CLI.
"""
