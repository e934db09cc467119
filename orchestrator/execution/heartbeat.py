"""Execution: the heartbeat array -- what the master is doing now (phase, macro step, time,
instance being called, rows recorded, stop requests). Shared memory in a worker process, read by
:mod:`pppauv_cosim.execution.supervisor`.

May import: the standard library only."""
from __future__ import annotations

import ctypes
import signal
import threading



# ----------------------------------------------------------------------------------------------
# heartbeat: what the master is doing now (read by the supervisor of a worker process)

#: slots of the heartbeat array (ctypes c_double[16], shared memory in a worker process)
HB_PHASE, HB_STEP, HB_TIME, HB_INST, HB_ROWS, HB_STOP, HB_STOP_SIG, HB_PID = range(8)
HB_SIZE = 16
#: phase codes (HB_PHASE): index in this tuple
PHASES = ("starting", "setup", "instantiate", "setupExperiment", "setting parameters",
          "setting start values", "enterInitializationMode",
          "initialization (propagating initial outputs)", "exitInitializationMode",
          "reading outputs after initialization", "run", "writing results", "shutdown",
          "postprocess", "done")
_PHASE_CODE = {p: i for i, p in enumerate(PHASES)}
#: coarse phase of a fine one (status.json ``phase``)
PHASE_GROUP = {p: ("instantiate" if 2 <= i <= 5 else "initialization" if 6 <= i <= 9 else p)
               for i, p in enumerate(PHASES)}
#: HB_INST while the master waits for the clock (simulation.real_time): no FMU is being called
INST_PACING = -2
#: stop requests (HB_STOP): a signal of this process, the supervisor's interrupt / run timeout
STOP_SIGNAL, STOP_INTERRUPT, STOP_TIMEOUT = 1, 2, 3


def new_heartbeat(buffer=None):
    """A heartbeat array; over ``buffer`` (e.g. a shared mmap) if given."""
    typ = ctypes.c_double * HB_SIZE
    hb = typ.from_buffer(buffer) if buffer is not None else typ()
    hb[HB_INST] = -1
    return hb


#: the signals that stop a run cleanly (a terminal's hangup like a kill)
STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, n))


class SignalScope:
    """A context that routes ``signals`` to :meth:`_handler` while it is open (main thread only:
    elsewhere, or where a signal cannot be caught, nothing changes) and puts the previous
    handlers back on exit. The master's stop request and the supervisor's counter subclass it."""

    def __init__(self, signals=STOP_SIGNALS):
        self._signals = tuple(signals)
        self._old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in self._signals:
                try:
                    self._old[sig] = signal.signal(sig, self._handler)
                except (ValueError, OSError):
                    pass
        return self

    def _handler(self, signum, frame):
        raise NotImplementedError

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            try:
                signal.signal(sig, old)
            except (ValueError, OSError):
                pass
        return False


def parent_death_signal(sig) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent dies (Linux
    ``prctl(PR_SET_PDEATHSIG)``); False where that is not available (the callers then rely on
    their watchdog thread alone)."""
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(1, int(sig), 0, 0, 0) == 0          # 1 = PR_SET_PDEATHSIG
    except Exception:
        return False
