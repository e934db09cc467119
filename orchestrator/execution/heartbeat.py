"""Execution: the heartbeat array -- what the master is doing now (phase, macro step, time,
instance being called, rows recorded, stop requests). Shared memory in a worker process, read by
:mod:`pppauv_cosim.execution.supervisor`.

May import: the standard library only."""
from __future__ import annotations

import ctypes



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
#: stop requests (HB_STOP): a signal of this process, the supervisor's interrupt / run timeout
STOP_SIGNAL, STOP_INTERRUPT, STOP_TIMEOUT = 1, 2, 3


def new_heartbeat(buffer=None):
    """A heartbeat array; over ``buffer`` (e.g. a shared mmap) if given."""
    typ = ctypes.c_double * HB_SIZE
    hb = typ.from_buffer(buffer) if buffer is not None else typ()
    hb[HB_INST] = -1
    return hb


