"""Process settings of the command-line program that cut its fixed start-up cost (issue 10 item 5).

A short run (``pppauv-cosim scenarios/formation_native.toml --stop 200`` takes ~0.5 s) is
dominated by what happens before the first step. Two costs there are not the program's work:

* :func:`single_threaded_blas` -- numpy's bundled OpenBLAS starts one thread per core when numpy
  is imported, and numpy's import runs a BLAS call (its FPE check) after which those threads
  busy-wait for a while: ~30-50 ms of CPU per command, on a core another process could use. The
  program's own linear algebra is 5x5 (SPEC §1 mass matrix), so the command asks for one BLAS
  thread -- unless the user chose a count (``OPENBLAS_NUM_THREADS``, ``GOTO_NUM_THREADS`` or
  ``OMP_NUM_THREADS`` set: left alone) or numpy is already imported (too late: nothing changes).
  The results do not depend on it (same LAPACK routines, one thread for such sizes anyway).
* :func:`setup_phase` -- the cyclic garbage collector runs ~20 full passes over the objects that
  importing numpy, fmpy and the package creates (none of them garbage): ~20-30 ms. The collector
  is paused while the modules are imported and the scenario is set up, then the objects made so
  far are moved to the permanent generation (``gc.freeze()``: later collections, and the forked
  worker, skip them) and the collector runs as usual for the run itself.

Neither changes a result or a file of ours; both are used by :mod:`pppauv_cosim.cli` only (the
Python API leaves the process as the caller set it up). ``OPENBLAS_NUM_THREADS=1`` is an
environment variable, so the worker and every child process of the command inherit it: a
third-party pythonfmu FMU doing large numpy linear algebra runs its BLAS on one thread under
the command (set ``OPENBLAS_NUM_THREADS`` yourself to choose; README "Start-up cost").

May import: the standard library.
"""
from __future__ import annotations

import contextlib
import gc
import os
import sys

#: the variables OpenBLAS reads for its thread count, in its order of precedence
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def single_threaded_blas(environ=None) -> bool:
    """Set ``OPENBLAS_NUM_THREADS=1`` before numpy is imported, unless a thread count is set
    already; True if it was set here."""
    env = os.environ if environ is None else environ
    if "numpy" in sys.modules or any(env.get(v) for v in BLAS_THREAD_VARIABLES):
        return False
    env["OPENBLAS_NUM_THREADS"] = "1"
    return True


@contextlib.contextmanager
def setup_phase():
    """The garbage collector paused for the block (imports and setup), then the objects made so
    far frozen (``gc.freeze``) and the collector back to how it was."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()
        if was_enabled:
            gc.enable()
