"""Execution: the co-simulation master on ``fmpy.fmi2.FMU2Slave``.

* one extracted copy per FMU file (cached per process), one FMU2Slave per instance;
* instantiate, setupExperiment, parameters and input starts, enterInitializationMode,
  propagation of initial outputs along the connections in dependency order (a few passes, until
  nothing changes), exitInitializationMode;
* a fixed-step loop driven by an :class:`Algorithm` (:class:`GaussSeidel` or :class:`Jacobi`);
  an instance with ``rate = k`` steps every k macro steps with ``k*h``;
* observers watch the run: the recorder (decimated samples), the progress bar;
* a failure (FMI status > warning, a Python exception, a non-finite connected or recorded output,
  a timeout) or Ctrl-C stops the run cleanly: results so far are kept, ``status.json`` names the
  instance, the variable, the time and the kind of failure. An instance whose FMI call failed is
  neither terminated nor freed (pythonfmu may segfault in fmi2FreeInstance after a model
  exception), and the results are on disk before any instance is freed;
* a heartbeat array (phase, macro step, time, index of the instance being called, rows) is
  updated as the run goes; in a worker process (:mod:`orchestrator.supervisor`) it lives in
  shared memory and the supervisor watches it for timeouts and names the block a crash hit.

The hot loop calls the FMI functions through fmpy's ctypes function pointers with value-reference
and value arrays built once (no per-step dict lookups or ctypes allocations).

:func:`run_scenario` is the Python API: load + setup + run + record + metrics/plots hooks.
"""
from __future__ import annotations

import atexit
import ctypes
import math
import os
import platform
import shutil
import signal
import sys
import tempfile
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from operator import itemgetter
from pathlib import Path

from .errors import (EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, RunFailure, ScenarioError)
from .scenario import Scenario, load_scenario
from .system import System, build_system

# ----------------------------------------------------------------------------------------------
# extraction cache

_EXTRACTED: dict = {}   # sha256 -> folder
_EXTRACT_ROOT: list = []


def _cleanup_extracted():
    for d in _EXTRACT_ROOT:
        shutil.rmtree(d, ignore_errors=True)


def extracted_dir(fmu) -> str:
    """Folder with the extracted FMU (one per FMU file content, kept for the process)."""
    d = _EXTRACTED.get(fmu.sha256)
    if d is not None and os.path.isdir(d):
        return d
    from fmpy import extract

    if not _EXTRACT_ROOT:
        _EXTRACT_ROOT.append(tempfile.mkdtemp(prefix="pppauv-cosim-fmus-"))
        atexit.register(_cleanup_extracted)
    d = os.path.join(_EXTRACT_ROOT[0], f"{fmu.model_identifier}-{fmu.sha256[:16]}")
    if not os.path.isdir(d):
        extract(str(fmu.path), unzipdir=d)
    _EXTRACTED[fmu.sha256] = d
    return d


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


# ----------------------------------------------------------------------------------------------
# runtime of one instance


_ACTIVE: list = []        # masters running now (messages go to the innermost)
_CALLBACKS: list = []     # the one fmi2CallbackFunctions of the process (never freed)


def _dispatch_log(env, name, status, category, message):
    if _ACTIVE:
        _ACTIVE[-1]._logger(env, name, status, category, message)


def _shared_callbacks():
    """One callbacks struct for every instance of the process, kept alive for ever: instances
    left unfreed after a failure keep a pointer to it. No fmpy.logging.addLoggerProxy: it keeps
    the Python logger in a process-global C variable that every FMU loaded later (also with
    fmpy's default callbacks) then calls. Messages therefore arrive unformatted (printf
    arguments not expanded); pythonfmu passes the text itself."""
    if not _CALLBACKS:
        from fmpy.fmi1 import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(_dispatch_log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        cb.componentEnvironment = None
        _CALLBACKS.append(cb)
    return _CALLBACKS[0]


class _StepFail(Exception):
    """Internal: an FMI call returned > fmi2Warning."""

    def __init__(self, slot, func, status, t):
        self.slot, self.func, self.status, self.t = slot, func, status, t


class _NonFinite(Exception):
    def __init__(self, slot, var, value, t):
        self.slot, self.var, self.value, self.t = slot, var, value, t


_KIND_OF = {"Real": "R", "Integer": "I", "Enumeration": "I", "Boolean": "B"}


class Slot:
    """One FMU instance at run time: the FMU2Slave and the prebuilt arrays of the hot loop."""

    def __init__(self, inst, index: int):
        self.inst = inst
        self.name = inst.name
        self.index = index
        self.rate = inst.rate
        self.fmu = None          # FMU2Slave
        self.comp = None
        self.healthy = True      # False once an FMI call failed: never free it
        self.instantiated = False
        self.log = deque(maxlen=20)
        # per kind: vr list (python) built during wiring; arrays after finalize()
        self._out = {"R": [], "I": [], "B": []}
        self._out_names = {"R": [], "I": [], "B": []}
        self._in = {"R": [], "I": [], "B": []}
        self.links = []          # feedthrough links: (dst_buf, c, d, src_buf, a, b, gains, offsets)
        self.snap_links = []     # snapshot links (read at the start of the macro step)
        self.outs = []           # (fn, vr_arr, n, buf, kind)
        self.ins = []            # (fn, vr_arr, n, buf)
        self.rbuf = None         # Real output buffer (for the finite check)
        self.rnames = []
        self.out_bufs = {}
        self.in_bufs = {}
        self.do_step = None
        self.h = 0.0

    # wiring ---------------------------------------------------------------------------------
    def add_out(self, kind, vr, name) -> int:
        self._out[kind].append(vr)
        self._out_names[kind].append(name)
        return len(self._out[kind]) - 1

    def add_in(self, kind, vr) -> int:
        self._in[kind].append(vr)
        return len(self._in[kind]) - 1

    def finalize(self, fmu):
        from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference

        self.fmu = fmu
        self.comp = fmu.component
        f = fmu._functions
        ctype = {"R": fmi2Real, "I": fmi2Integer, "B": fmi2Boolean}
        get = {"R": f["fmi2GetReal"], "I": f["fmi2GetInteger"], "B": f["fmi2GetBoolean"]}
        put = {"R": f["fmi2SetReal"], "I": f["fmi2SetInteger"], "B": f["fmi2SetBoolean"]}
        self.get_fns, self.set_fns, self.ctypes_of = get, put, ctype
        self.do_step = f["fmi2DoStep"]
        for k in ("R", "I", "B"):
            vrs = self._out[k]
            buf = (ctype[k] * max(1, len(vrs)))()
            self.out_bufs[k] = buf
            if vrs:
                self.outs.append((get[k], (fmi2ValueReference * len(vrs))(*vrs), len(vrs), buf, k))
            vrs = self._in[k]
            ibuf = (ctype[k] * max(1, len(vrs)))()
            self.in_bufs[k] = ibuf
            if vrs:
                self.ins.append((put[k], (fmi2ValueReference * len(vrs))(*vrs), len(vrs), ibuf))
        if self._out["R"]:
            self.rbuf = self.out_bufs["R"]
            self.rnames = list(self._out_names["R"])
        # resolve link buffers now that every slot has buffers (done by the master)

    def make_getter(self, vars_):
        """(calls, order) reading `vars_` (list of Variable) grouped by kind."""
        from fmpy.fmi2 import fmi2ValueReference

        calls, order = [], []
        for k in ("R", "I", "B"):
            idx = [i for i, v in enumerate(vars_) if _KIND_OF[v.type] == k]
            if not idx:
                continue
            vrs = [vars_[i].vr for i in idx]
            buf = (self.ctypes_of[k] * len(vrs))()
            calls.append((self.get_fns[k], (fmi2ValueReference * len(vrs))(*vrs), len(vrs), buf, k))
            order.extend(idx)
        return calls, order


# ----------------------------------------------------------------------------------------------
# algorithms


class Algorithm:
    """Master algorithm interface: advance every (active) instance from t to t+h.

    ``bind(master)`` is called once before the loop; ``step(m, t)`` per macro step m (t = start
    + m*h). Implementations raise the master's internal failure exceptions; the master turns
    them into :class:`~orchestrator.errors.RunFailure`.
    """

    name = "abstract"

    def bind(self, master: "Master") -> None:
        self.master = master

    def step(self, m: int, t: float) -> None:  # pragma: no cover - interface
        raise NotImplementedError


def _copy(links):
    for dbuf, c, d, sbuf, a, b, g, o in links:
        if g is None:
            dbuf[c:d] = sbuf[a:b]
        else:
            dbuf[c:d] = [x * gi + oi for x, gi, oi in zip(sbuf[a:b], g, o)]


def _split_links(links):
    """(plain, scaled): plain links (gain 1, offset 0) as (dst_buf, c, d, src_buf, a, b) --
    a ctypes slice copy is faster than ctypes.memmove for these sizes (measured)."""
    plain, scaled = [], []
    for link in links:
        if link[6] is None:
            plain.append(link[:6])
        else:
            scaled.append(link)
    return plain, scaled


def _copy_split(plain, scaled):
    """Copy the links of :func:`_split_links`: plain ones as slices, scaled ones with gain/offset."""
    for dbuf, c, d, sbuf, a, b in plain:
        dbuf[c:d] = sbuf[a:b]
    for dbuf, c, d, sbuf, a, b, g, o in scaled:
        dbuf[c:d] = [x * gi + oi for x, gi, oi in zip(sbuf[a:b], g, o)]


def _set_inputs(s, t):
    """Set s's input buffers on the FMU; t (or None) names the time of a failure."""
    comp = s.comp
    for fn, vr, n, buf in s.ins:
        st = fn(comp, vr, n, buf)
        if st > 1:
            raise _StepFail(s, "fmi2Set*", st, t)


def _pull_inputs(s):
    """Copy connected source outputs into s's input buffers and set them on the FMU."""
    _copy(s.snap_links)
    _copy(s.links)
    _set_inputs(s, None)


#: FMI getter names per variable kind, for failure reports
GET_NAMES = {"R": "fmi2GetReal", "I": "fmi2GetInteger", "B": "fmi2GetBoolean"}


def _read_outputs(s, t):
    """Read s's outputs into its buffers; a non-OK status or a non-finite Real output at t fails."""
    comp = s.comp
    for fn, vr, n, buf, k in s.outs:
        st = fn(comp, vr, n, buf)
        if st > 1:
            raise _StepFail(s, GET_NAMES[k], st, t)
    rb = s.rbuf
    if rb is not None:
        x = sum(rb[:])
        if x - x != 0.0:
            for i, v in enumerate(rb):
                if not math.isfinite(v):
                    raise _NonFinite(s, s.rnames[i], v, t)


class GaussSeidel(Algorithm):
    """Snapshot links (from outputs without direct feedthrough, and cut loop links) are read at
    the start of the macro step (outputs at t); then the instances step one after the other in
    ``system.order`` and each feedthrough link is read right before its destination steps (after
    its source stepped, if the source comes first). See docs/ARCHITECTURE.md."""

    name = "gauss-seidel"

    def step(self, m, t):
        h = self.master.h
        n = self.master.n_steps
        beat = self.master.beat
        active = self.master.schedule(m)
        for s in active:
            _copy_split(s.sn_plain, s.sn_scaled)
        for s in active:
            _copy_split(s.ft_plain, s.ft_scaled)
            beat[HB_INST] = s.index
            _set_inputs(s, t)
            hs = s.h if m + s.rate <= n else (n - m) * h
            st = s.do_step(s.comp, t, hs, 1)
            if st > 1:
                raise _StepFail(s, "fmi2DoStep", st, t)
            _read_outputs(s, t + hs)


class Jacobi(Algorithm):
    """All instances read the outputs at t, then all step (one step of delay on every link)."""

    name = "jacobi"

    def step(self, m, t):
        h = self.master.h
        n = self.master.n_steps
        beat = self.master.beat
        active = self.master.schedule(m)
        for s in active:
            beat[HB_INST] = s.index
            _copy_split(s.all_plain, s.all_scaled)
            _set_inputs(s, t)
        for s in active:
            hs = s.h if m + s.rate <= n else (n - m) * h
            beat[HB_INST] = s.index
            st = s.do_step(s.comp, t, hs, 1)
            if st > 1:
                raise _StepFail(s, "fmi2DoStep", st, t)
        for s in active:
            hs = s.h if m + s.rate <= n else (n - m) * h
            beat[HB_INST] = s.index
            _read_outputs(s, t + hs)


ALGORITHMS = {"gauss-seidel": GaussSeidel, "jacobi": Jacobi}


# ----------------------------------------------------------------------------------------------
# observers


class Observer:
    """Watches a run. ``start(master)``, ``sample(t, row)`` at every output sample,
    ``progress(m)`` now and then, ``finish(status)``."""

    def start(self, master):
        pass

    def sample(self, t, row):
        pass

    def progress(self, m):
        pass

    def finish(self, status):
        pass


class ProgressBar(Observer):
    def __init__(self, file=None):
        self.file = file or sys.stderr
        self.bar = None
        self.last = 0

    def start(self, master):
        from tqdm import tqdm

        self.master = master
        self.bar = tqdm(total=master.n_steps, unit="step", file=self.file, mininterval=0.5,
                        dynamic_ncols=True, leave=False, desc=master.system.scenario.stem)

    def progress(self, m):
        if self.bar is not None:
            self.bar.update(m - self.last)
            self.last = m

    def finish(self, status):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


# ----------------------------------------------------------------------------------------------
# master


class _Interrupt:
    """SIGINT/SIGTERM -> a stop request in the heartbeat, checked once per macro step (never
    interrupts an FMU call). A second SIGINT raises KeyboardInterrupt (in-process only)."""

    def __init__(self, beat=None, signals=(signal.SIGINT, signal.SIGTERM)):
        self.flag = beat if beat is not None else new_heartbeat()
        self.signame = None
        self._old = {}
        self._signals = signals

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in self._signals:
                try:
                    self._old[sig] = signal.signal(sig, self._handler)
                except (ValueError, OSError):
                    pass
        return self

    def _handler(self, signum, frame):
        if self.flag[HB_STOP] and signum == signal.SIGINT:
            raise KeyboardInterrupt   # second Ctrl-C: stop now
        self.signame = signal.Signals(signum).name
        self.flag[HB_STOP_SIG] = signum
        self.flag[HB_STOP] = STOP_SIGNAL

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            try:
                signal.signal(sig, old)
            except (ValueError, OSError):
                pass
        return False


class _PythonWarningsToLog:
    """During a run, Python warnings (pythonfmu models run in this interpreter and may call
    warnings.warn) go to fmu_messages.log as one line each instead of the terminal."""

    def __init__(self, sink):
        self.sink = sink
        self.count = 0
        self._old = None

    def __enter__(self):
        import warnings

        self._old = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            self.count += 1
            try:
                self.sink("python", f"[WARNING] {category.__name__}: {message} "
                                    f"({os.path.basename(str(filename))}:{lineno})")
            except Exception:
                pass

        warnings.showwarning = show
        return self

    def __exit__(self, *exc):
        import warnings

        warnings.showwarning = self._old
        return False


class Master:
    """Runs a checked :class:`~orchestrator.system.System`. ``recorder`` gets ``write(t, row)``
    (row in ``system.signals`` order); observers get the same samples."""

    def __init__(self, system: System, recorder=None, observers=(), algorithm: Algorithm | None = None,
                 log=None, message_sink=None, beat=None):
        self.system = system
        self.beat = beat if beat is not None else new_heartbeat()
        sim = system.simulation
        self.recorder = recorder
        self.observers = list(observers)
        self.algorithm = algorithm or ALGORITHMS[sim.algorithm]()
        self.log = log or (lambda msg: None)
        self.message_sink = message_sink
        self.h = sim.step
        self.t0 = sim.start
        self.n_steps = sim.n_steps
        self.record_every = sim.record_every
        self.steps_done = 0
        self.time = sim.start
        self.slots: dict = {}
        self._ordered: list = []
        self._callbacks = None
        self.rows = 0
        self.step_timeout = getattr(sim, "step_timeout", 0.0) or 0.0
        self._phase_v = ("starting", None)
        self._shut = False
        self._hard_interrupt = False

    @property
    def _phase(self):
        return self._phase_v

    @_phase.setter
    def _phase(self, value):
        """(what, slot): also published in the heartbeat (phase code, instance index)."""
        self._phase_v = value
        what, s = value
        code = _PHASE_CODE.get(what)
        if code is None:
            code = _PHASE_CODE["setting parameters"] if what.startswith("setting") else \
                _PHASE_CODE["setup"]
        self.beat[HB_PHASE] = code
        self.beat[HB_INST] = s.index if s is not None else -1

    # setup ----------------------------------------------------------------------------------
    def _logger(self, env, name, status, category, message):
        try:
            n = name.decode("utf-8", "replace") if name else "?"
            msg = message.decode("utf-8", "replace") if message else ""
            label = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"][status] \
                if 0 <= status < 6 else str(status)
            s = self.slots.get(n)
            line = f"[{label}] {msg}"
            if s is not None:
                s.log.append(line)
            if self.message_sink is not None:
                self.message_sink(n, line)
        except Exception:
            pass

    def _make_callbacks(self):
        return _shared_callbacks()

    def _wire(self):
        sysm = self.system
        order = sysm.order
        self.slots = {n: Slot(sysm.instances[n], i) for i, n in enumerate(order)}
        self._ordered = [self.slots[n] for n in order]
        # group connections by (src, dst, kind) -> contiguous segments
        groups: dict = {}
        for c in sysm.connections:
            k = _KIND_OF[c.src_var.type]
            groups.setdefault((c.src, c.dst, k, c.snapshot), []).append(c)
        self._link_specs = []
        for (src, dst, k, snap), conns in groups.items():
            ss, ds = self.slots[src], self.slots[dst]
            a = len(ss._out[k])
            c0 = len(ds._in[k])
            for c in conns:
                ss.add_out(k, c.src_var.vr, c.src_var.name)
                ds.add_in(k, c.dst_var.vr)
            b, c1 = a + len(conns), c0 + len(conns)
            gains = [c.gain for c in conns]
            offs = [c.offset for c in conns]
            trivial = all(g == 1.0 for g in gains) and all(o == 0.0 for o in offs)
            self._link_specs.append((snap, ds, k, c0, c1, ss, a, b, None if trivial else gains,
                                     None if trivial else offs))

    def _instantiate(self):
        from fmpy.fmi2 import FMU2Slave

        cb = self._make_callbacks()
        stop = self.t0 + self.n_steps * self.h
        for s in self._ordered:
            fi = s.inst.fmu
            self._phase = ("instantiate", s)
            fmu = FMU2Slave(guid=fi.guid, unzipDirectory=extracted_dir(fi),
                            modelIdentifier=fi.model_identifier, instanceName=s.name)
            try:
                fmu.instantiate(visible=False, callbacks=cb, loggingOn=True)
            except Exception:
                s.fmu = fmu
                s.healthy = False
                raise
            s.fmu = fmu
            s.instantiated = True
            s.finalize(fmu)
            s.h = self.h * s.rate
            self._phase = ("setupExperiment", s)
            fmu.setupExperiment(startTime=self.t0, stopTime=stop)
            self._set_values(s, s.inst.parameters, "parameters")
            self._set_values(s, s.inst.starts, "start values")
        for snap, ds, k, c0, c1, ss, a, b, g, o in self._link_specs:
            link = (ds.in_bufs[k], c0, c1, ss.out_bufs[k], a, b, g, o)
            (ds.snap_links if snap else ds.links).append(link)
        for s in self._ordered:
            s.all_links = s.snap_links + s.links
            s.sn_plain, s.sn_scaled = _split_links(s.snap_links)
            s.ft_plain, s.ft_scaled = _split_links(s.links)
            s.all_plain, s.all_scaled = _split_links(s.all_links)

    def _set_values(self, s, settings, what):
        if not settings:
            return
        by = {}
        for st in settings:
            by.setdefault(st.var.type, []).append(st)
        fmu = s.fmu
        self._phase = (f"setting {what}", s)
        for t, lst in by.items():
            vrs = [x.var.vr for x in lst]
            vals = [x.value for x in lst]
            if t == "Real":
                fmu.setReal(vrs, vals)
            elif t in ("Integer", "Enumeration"):
                fmu.setInteger(vrs, vals)
            elif t == "Boolean":
                fmu.setBoolean(vrs, [bool(v) for v in vals])
            elif t == "String":
                fmu.setString(vrs, vals)

    def _initialize(self):
        for s in self._ordered:
            self._phase = ("enterInitializationMode", s)
            s.fmu.enterInitializationMode()
        # propagate initial outputs in dependency order until nothing changes
        init_order = self._ordered
        passes = max(2, min(len(init_order) + 1, 20))
        prev = None
        for _ in range(passes):
            for s in init_order:
                self._phase = ("initialization (propagating initial outputs)", s)
                _pull_inputs(s)
                _read_outputs(s, self.t0)
            snap = [tuple(s.out_bufs[k][:]) for s in init_order for k in ("R", "I", "B")]
            if snap == prev:
                break
            prev = snap
        else:
            self.log(f"warning: initial outputs did not settle in {passes} passes "
                     "(algebraic loop?); continuing")
        for s in init_order:
            self._phase = ("exitInitializationMode", s)
            s.fmu.exitInitializationMode()
        for s in init_order:
            self._phase = ("reading outputs after initialization", s)
            _read_outputs(s, self.t0)

    def _build_recording(self):
        sigs = self.system.signals
        per_slot: dict = {}
        for j, sg in enumerate(sigs):
            per_slot.setdefault(sg.instance, []).append((j, sg.var))
        calls, order = [], []
        for name, lst in per_slot.items():
            s = self.slots[name]
            vars_ = [v for _, v in lst]
            c, o = s.make_getter(vars_)
            for fn, vr, n, buf, k in c:
                calls.append((s, fn, vr, n, buf, k))
            order.extend(lst[i][0] for i in o)
        # concat order -> signal order
        perm = [0] * len(order)
        for pos, j in enumerate(order):
            perm[j] = pos
        self._rec_calls = calls
        self._rec_perm = itemgetter(*perm) if len(perm) > 1 else (
            (lambda v: (v[0],)) if perm else (lambda v: ()))
        self._rec_names = [sg.name for sg in sigs]
        self._rec_order = order
        self._rec_real = []     # positions (in concat) of Real values for the finite check
        pos = 0
        for s, fn, vr, n, buf, k in calls:
            if k == "R":
                self._rec_real.append((pos, pos + n, s))
            pos += n

    def _sample(self, t):
        vals = []
        beat = self.beat
        for s, fn, vr, n, buf, k in self._rec_calls:
            beat[HB_INST] = s.index
            st = fn(s.comp, vr, n, buf)
            if st > 1:
                raise _StepFail(s, "fmi2Get* (recording)", st, t)
            vals.extend(buf[:])
        row = self._rec_perm(vals)
        for a, b, s in self._rec_real:
            x = sum(vals[a:b])
            if x - x != 0.0:
                for i in range(a, b):
                    if not math.isfinite(vals[i]):
                        j = self._rec_perm_index(i)
                        raise _NonFinite(s, self.system.signals[j].var.name, vals[i], t)
        if self.recorder is not None:
            self.recorder.write(t, row)
        for ob in self.observers:
            ob.sample(t, row)
        self.rows += 1
        beat[HB_ROWS] = self.rows

    def _rec_perm_index(self, concat_pos):
        return self._rec_order[concat_pos]

    def schedule(self, m):
        return self._schedule[m % self._period]

    def _build_schedule(self):
        rates = [s.rate for s in self._ordered]
        period = 1
        for r in rates:
            period = period * r // math.gcd(period, r)
            if period > 4096:
                break
        if period <= 4096:
            self._period = period
            self._schedule = [[s for s in self._ordered if m % s.rate == 0] for m in range(period)]
        else:
            self._period = 1
            ordered = self._ordered
            self.schedule = lambda m: [s for s in ordered if m % s.rate == 0]

    # run ------------------------------------------------------------------------------------
    def _slot_fields(self, s):
        return {"instance": s.name if s is not None else None,
                "model": s.inst.model_name if s is not None else None,
                "log": list(s.log) if s is not None else []}

    def run(self, interrupt: _Interrupt | None = None, timeout: float = 0.0, shutdown: bool = True):
        """Run to the end. Returns None on success; raises RunFailure (after cleanup).
        ``shutdown=False``: leave the instances alive; call :meth:`shutdown` later (after the
        results are safe on disk: pythonfmu may crash in fmi2FreeInstance)."""
        failure = None
        wall0 = time.perf_counter()
        self._phase = ("setup", None)
        _ACTIVE.append(self)
        try:
            self._wire()
            self._build_schedule()
            self._instantiate()
            self._build_recording()
            self._initialize()
            for ob in self.observers:
                ob.start(self)
            self._phase = ("reading outputs after initialization", None)
            self._sample(self.t0)
            self._phase = ("run", None)
            self._loop(interrupt, timeout, wall0)
        except _StepFail as e:
            e.slot.healthy = False
            tt = e.t if e.t is not None else self.time
            failure = RunFailure(
                f"{e.slot.name} ({e.slot.inst.model_name}): {e.func} returned status "
                f"{_status_name(e.status)} at t = {tt!r}" + _last_log(e.slot),
                time=tt, fmi_status=e.status, kind="fmi_status",
                phase=PHASE_GROUP.get(self._phase[0], self._phase[0]), step=self.steps_done,
                how={"call": e.func, "fmi_status": _status_name(e.status)},
                **self._slot_fields(e.slot))
        except _NonFinite as e:
            failure = RunFailure(
                f"{e.slot.name}.{e.var} is {e.value!r} at t = {e.t!r} (non-finite output)",
                variable=e.var, time=e.t, value=e.value, kind="non_finite",
                phase=PHASE_GROUP.get(self._phase[0], self._phase[0]), step=self.steps_done,
                how={"value": repr(e.value)}, **self._slot_fields(e.slot))
        except RunFailure as e:
            failure = e
            if failure.phase is None:
                failure.phase = PHASE_GROUP.get(self._phase[0], self._phase[0])
            if failure.step is None:
                failure.step = self.steps_done
        except KeyboardInterrupt:
            failure = RunFailure(f"interrupted (Ctrl-C) at t = {self.time!r}",
                                 status="interrupted", time=self.time, kind="interrupted",
                                 phase=PHASE_GROUP.get(self._phase[0], self._phase[0]),
                                 step=self.steps_done, how={"signal": "SIGINT"})
            self._hard_interrupt = True
        except Exception as e:
            from fmpy.fmi1 import FMICallException

            what, s = self._phase
            if s is not None and (isinstance(e, FMICallException) or what == "instantiate"):
                s.healthy = False
            name = s.name if s is not None else None
            model = f" ({s.inst.model_name})" if s is not None else ""
            failure = RunFailure(
                f"{name or 'master'}{model}: {what} failed at t = {self.time!r}: "
                f"{type(e).__name__}: {e}" + (_last_log(s) if s is not None else ""),
                time=self.time, fmi_status=getattr(e, "status", None), kind="exception",
                phase=PHASE_GROUP.get(what, what), step=self.steps_done,
                how={"exception": type(e).__name__}, **self._slot_fields(s))
            failure.traceback = traceback.format_exc()
        finally:
            for ob in self.observers:
                try:
                    ob.finish("failed" if failure else "ok")
                except Exception:
                    pass
            if shutdown:
                self.shutdown()
        if failure is not None:
            raise failure

    def _stop_requested(self, interrupt, t):
        code = int(self.beat[HB_STOP])
        sig = int(self.beat[HB_STOP_SIG])
        try:
            signame = signal.Signals(sig).name if sig else None
        except ValueError:
            signame = f"signal {sig}"
        if code == STOP_TIMEOUT:
            lim = self.system.simulation.timeout
            return RunFailure(f"timeout: the run took longer than simulation.timeout = {lim} s of "
                              f"wall time (t = {t!r})", time=t, kind="timeout",
                              how={"limit_s": lim})
        if code == STOP_INTERRUPT:
            return RunFailure(f"interrupted ({signame or 'signal'} to the supervisor) at t = {t!r}",
                              status="interrupted", time=t, kind="interrupted",
                              how={"signal": signame})
        signame = (interrupt.signame if interrupt is not None else None) or signame or "signal"
        return RunFailure(f"interrupted ({signame}) at t = {t!r}", status="interrupted", time=t,
                          kind="interrupted", how={"signal": signame})

    def _loop(self, interrupt, timeout, wall0):
        step = self.algorithm.step
        self.algorithm.bind(self)
        t0, h, n = self.t0, self.h, self.n_steps
        rec = self.record_every
        beat = self.beat
        st_to = self.step_timeout
        clock = time.perf_counter
        progress = [ob for ob in self.observers if type(ob).progress is not Observer.progress]
        pstride = max(1, n // 500)
        next_rec = rec
        next_prog = pstride
        c0 = 0.0
        for m in range(n):
            t = t0 + m * h
            if beat[HB_STOP]:
                raise self._stop_requested(interrupt, t)
            self.time = t
            beat[HB_STEP] = m
            beat[HB_TIME] = t
            if st_to:
                c0 = clock()
            step(m, t)
            m1 = m + 1
            self.steps_done = m1
            if m1 == next_rec or m1 == n:
                tn = t0 + m1 * h
                self.time = tn
                self._sample(tn)
                next_rec += rec
                if timeout and clock() - wall0 > timeout:
                    raise RunFailure(f"timeout: the run took longer than simulation.timeout = "
                                     f"{timeout} s of wall time (t = {tn!r})", time=tn,
                                     kind="timeout", how={"limit_s": timeout})
            if st_to:
                took = clock() - c0
                if took > st_to:
                    raise RunFailure(
                        f"step_timeout: macro step {m} (t = {t!r}) took {took:.3g} s of wall time, "
                        f"more than simulation.step_timeout = {st_to} s", time=t,
                        kind="step_timeout", how={"limit_s": st_to, "took_s": took})
            if m1 == next_prog:
                next_prog += pstride
                for ob in progress:
                    ob.progress(m1)
        self.time = t0 + n * h
        beat[HB_STEP] = n
        beat[HB_TIME] = self.time

    def shutdown(self):
        """Terminate and free the healthy instances (once)."""
        if self._shut:
            return
        self._shut = True
        try:
            self._shutdown(hard=self._hard_interrupt)
        finally:
            if self in _ACTIVE:
                _ACTIVE.remove(self)

    def _shutdown(self, hard=False):
        if hard:
            return   # a second Ctrl-C: an FMU call may have been interrupted; touch nothing
        for s in self._ordered:
            if s.fmu is None or not s.instantiated or not s.healthy:
                continue
            self.beat[HB_INST] = s.index
            try:
                s.fmu.terminate()
            except Exception:
                s.healthy = False
                continue
            try:
                s.fmu.freeInstance()
            except Exception:
                pass
        self.beat[HB_INST] = -1


def _status_name(st):
    return {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}.get(st, str(st))


def _last_log(s) -> str:
    if s is None or not s.log:
        return ""
    last = " | ".join(" ".join(x.split()) for x in list(s.log)[-2:])
    return f"; FMU says: {last[:400]}"


# ----------------------------------------------------------------------------------------------
# Python API


@dataclass
class RunResult:
    status: str                      # ok | failed | interrupted
    run_dir: Path | None
    series: dict                     # {'time': ndarray, 'inst.var': ndarray} (decimated)
    system: System
    wall_time: float
    message: str = ""
    failure: RunFailure | None = None
    steps_done: int = 0
    warnings: list = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        if self.status == "ok":
            return EXIT_OK
        return EXIT_INTERRUPTED if self.status == "interrupted" else EXIT_FAILED

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def _versions() -> dict:
    from importlib import metadata

    out = {}
    for pkg in ("pppauv-cosim", "fmpy", "pythonfmu", "numpy", "scipy", "tqdm", "pyarrow",
                "matplotlib"):
        try:
            out[pkg] = metadata.version(pkg)
        except Exception:
            out[pkg] = None
    if out.get("pppauv-cosim") is None:
        from . import __version__

        out["pppauv-cosim"] = __version__ + " (source tree)"
    return out


def _git_commit() -> str | None:
    try:
        import subprocess

        root = Path(__file__).resolve().parent.parent
        if not (root / ".git").exists():
            return None
        r = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                           text=True, timeout=5)
        if r.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--",
                                "orchestrator", "fmu_src"], capture_output=True, text=True,
                               timeout=5).stdout.strip()
        return r.stdout.strip() + ("-dirty" if dirty else "")
    except Exception:
        return None


def metadata_for(system: System, run_dir: Path, argv=None) -> dict:
    import hashlib
    import json

    sc = system.scenario
    resolved = sc.resolved()
    canon = json.dumps(resolved, sort_keys=True, default=str).encode()
    scen_sha = None
    if sc.path is not None:
        try:
            scen_sha = hashlib.sha256(sc.path.read_bytes()).hexdigest()
        except OSError:
            pass
    return {
        "tool": "pppauv-cosim",
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "run_dir": str(run_dir),
        "scenario_file": str(sc.path.resolve()) if sc.path is not None else None,
        "scenario_sha256": scen_sha,
        "resolved_scenario": resolved,
        "resolved_scenario_sha256": hashlib.sha256(canon).hexdigest(),
        "overrides": list(sc.overrides),
        "seed": system.simulation.seed,
        "algorithm": system.simulation.algorithm,
        "step": system.simulation.step,
        "n_steps": system.simulation.n_steps,
        "record_every": system.simulation.record_every,
        "order": list(system.order),
        "cycle_breaks": list(system.cycle_breaks),
        "vehicles": [v.as_dict() for v in system.vehicles],
        "signals": system.signal_names,
        "fmus": {k: {"spec": f.spec, "path": str(f.path), "sha256": f.sha256,
                     "model_name": f.model_name, "guid": f.guid,
                     "generation_tool": f.generation_tool, "builtin": f.builtin}
                 for k, f in system.fmus.items()},
        "warnings": list(system.warnings),
        "packages": _versions(),
        "python": sys.version,
        "platform": platform.platform(),
        "machine": platform.machine(),
        "argv": list(argv) if argv is not None else list(sys.argv),
        "git_commit": _git_commit(),
        "wall_time": None,
    }


def setup(source, overrides=None, log=None) -> System:
    """Load and check a scenario (no FMU is instantiated)."""
    sc = source if isinstance(source, Scenario) else load_scenario(source, overrides)
    return build_system(sc, log=log)


def run_system(system: System, out_dir=None, overwrite=False, quiet=True, log=None,
               postprocess=True, progress=None, argv=None, isolate=False) -> RunResult:
    """Run a checked system; record into a new run folder. See :func:`run_scenario`.

    ``isolate=True``: run the FMUs in a worker process supervised by this one
    (:mod:`orchestrator.supervisor`): a crashing, hanging or self-killing FMU cannot take this
    process down, ``simulation.step_timeout`` / ``timeout`` stop a hung call, and ``status.json``
    names the block, the time and how it failed. ``False``: everything in this process."""
    from . import recording

    emit = log or (lambda msg: None)
    sc = system.scenario
    run_dir = recording.make_run_dir(sc.outputs["directory"], sc.stem, out=out_dir,
                                     overwrite=overwrite)
    use_worker = False
    if isolate:
        from . import supervisor

        use_worker = supervisor.available()
        if not use_worker:
            emit("warning: no os.fork on this platform; running the FMUs in this process")
    meta = metadata_for(system, run_dir, argv)
    meta["execution"] = "worker" if use_worker else "in-process"
    recording.write_json_atomic(run_dir / "metadata.json", meta)
    status = {"status": "running", "message": "", "instance": None, "variable": None,
              "time": None, "steps_done": 0, "steps_total": system.simulation.n_steps,
              "pid": os.getpid(), "execution": meta["execution"]}
    recording.write_json_atomic(run_dir / "status.json", status)
    show_bar = progress if progress is not None else (not quiet and sys.stderr.isatty())
    if use_worker:
        return supervisor.run_supervised(system, run_dir, meta, emit=emit,
                                         postprocess=postprocess, show_bar=show_bar)
    return execute(system, run_dir, meta, emit=emit, postprocess=postprocess,
                   observers=[ProgressBar()] if show_bar else [])


def failure_fields(failure: RunFailure | None) -> dict:
    """The status.json fields describing a failure (all None for a successful run)."""
    f = failure
    return {"instance": f.instance if f else None,
            "model": f.model if f else None,
            "variable": f.variable if f else None,
            "value": repr(f.value) if f and f.value is not None else None,
            "fmi_status": f.fmi_status if f else None,
            "kind": f.kind if f else None,
            "phase": f.phase if f else None,
            "how": dict(f.how) if f else None,
            "step": f.step if f else None,
            "log": list(f.log) if f else []}


def execute(system: System, run_dir: Path, meta: dict, *, emit=None, postprocess=True,
            observers=(), beat=None, flush_seconds: float = 1.0, signals=None) -> RunResult:
    """Run ``system`` in this process into the prepared ``run_dir`` (metadata.json written).

    Order of the end (a crash in an FMU's fmi2FreeInstance must not lose anything): close and
    rename the time series, write status.json, then terminate/free the instances, then the
    metrics/plots hooks (status.json updated with their errors). ``beat``: the heartbeat array
    (shared with a supervisor); ``flush_seconds``: see TimeseriesRecorder; ``signals``: those
    turned into a clean stop (default SIGINT and SIGTERM)."""
    from . import recording

    emit = emit or (lambda msg: None)
    sc = system.scenario
    beat = beat if beat is not None else new_heartbeat()
    msg_file = [None]

    def sink(inst, line):
        if msg_file[0] is None:   # line-buffered: a crash right after a message keeps it
            msg_file[0] = open(run_dir / "fmu_messages.log", "a", encoding="utf-8", buffering=1)
        msg_file[0].write(f"{inst}: {' '.join(line.splitlines())}\n")

    kinds = [_KIND_OF[s.var.type] for s in system.signals]
    n_rows = system.simulation.n_steps // system.simulation.record_every + 2
    rec = recording.TimeseriesRecorder(run_dir, system.signal_names, kinds, expected_rows=n_rows,
                                       fmt=sc.outputs["format"], flush_seconds=flush_seconds)
    master = Master(system, recorder=rec, observers=list(observers), log=emit, message_sink=sink,
                    beat=beat)
    failure = None
    warnings = list(system.warnings)
    wall0 = time.perf_counter()
    sig = (signal.SIGINT, signal.SIGTERM) if signals is None else signals
    with _Interrupt(beat, signals=sig) as intr, _PythonWarningsToLog(sink) as pyw:
        try:
            try:
                master.run(interrupt=intr, timeout=system.simulation.timeout, shutdown=False)
            except RunFailure as f:
                failure = f
            wall = time.perf_counter() - wall0
            beat[HB_PHASE] = _PHASE_CODE["writing results"]
            rec.close()
            if sc.outputs["format"] == "parquet":
                try:
                    rec.write_parquet()
                except ImportError:
                    warnings.append("outputs.format: parquet needs pyarrow (pip install pyarrow); "
                                    "only timeseries.csv was written")
                    emit("warning: " + warnings[-1])
                except Exception as exc:
                    warnings.append(f"outputs.format: writing parquet failed: {exc}")
                    emit("warning: " + warnings[-1])
            st = "ok" if failure is None else failure.status
            msg = "completed" if failure is None else failure.message
            sim_t = master.time - system.simulation.start
            status = {"status": st, "message": msg,
                      "time": failure.time if failure else master.time,
                      **failure_fields(failure),
                      "steps_done": master.steps_done, "steps_total": system.simulation.n_steps,
                      "sim_time": master.time, "rows": rec.rows,
                      "memory_stride": rec.memory_stride, "wall_time": wall,
                      "realtime_factor": (sim_t / wall) if wall > 0 else None,
                      "timeseries": recording.CSV_NAME,
                      "timeseries_sha256": recording.file_sha256(rec.final),
                      "execution": meta.get("execution", "in-process"), "pid": os.getpid()}
            if status["execution"] == "worker":    # this is the worker; pid = the supervisor
                status.update(pid=os.getppid(), worker_pid=os.getpid())
            if failure is not None and getattr(failure, "traceback", None):
                status["traceback"] = failure.traceback
            recording.write_json_atomic(run_dir / "status.json", status)
            beat[HB_PHASE] = _PHASE_CODE["shutdown"]
            master.shutdown()
        finally:
            if not rec.closed:      # an exception above: keep what was recorded
                try:
                    rec.close()
                except Exception:
                    pass
            master.shutdown()
            if msg_file[0] is not None:
                msg_file[0].close()
    if pyw.count:
        emit(f"warning: the FMUs issued {pyw.count} Python warning(s) during the run; see "
             f"{run_dir / 'fmu_messages.log'}")
    series = rec.series()
    result = RunResult(status=st, run_dir=run_dir, series=series, system=system, wall_time=wall,
                       message=msg, failure=failure, steps_done=master.steps_done,
                       warnings=warnings)
    if failure is None and postprocess:
        beat[HB_PHASE] = _PHASE_CODE["postprocess"]
        post = _postprocess(run_dir, series, system, emit)
        if post:
            status["postprocess_errors"] = post
            result.warnings.extend(post)
            recording.write_json_atomic(run_dir / "status.json", status)
    meta["wall_time"] = wall
    meta["warnings"] = warnings
    recording.write_json_atomic(run_dir / "metadata.json", meta)
    beat[HB_PHASE] = _PHASE_CODE["done"]
    return result


def _postprocess(run_dir, series, system, emit) -> list:
    """Call orchestrator.metrics.compute_and_write and orchestrator.plots.make_plots if those
    modules exist. Returns error messages (a failing hook never fails the run)."""
    import importlib
    import importlib.util

    errors = []
    for mod, fn in (("orchestrator.metrics", "compute_and_write"),
                    ("orchestrator.plots", "make_plots")):
        try:
            if importlib.util.find_spec(mod) is None:
                continue
        except (ImportError, ValueError):
            continue
        try:
            m = importlib.import_module(mod)
            f = getattr(m, fn, None)
            if f is None:
                continue
            f(run_dir, series, system)
        except Exception as exc:
            text = f"{mod}.{fn} failed: {type(exc).__name__}: {exc}"
            errors.append(text)
            emit("warning: " + text)
    return errors


def run_scenario(path_or_dict, overrides=None, out_dir=None, quiet=True, *, overwrite=False,
                 log=None, postprocess=True, progress=None, argv=None,
                 isolate=False) -> RunResult:
    """Load, check and run a scenario; returns a :class:`RunResult`.

    ``path_or_dict``: a TOML path or an equivalent dict; ``overrides``: ``['k=v', ...]`` as
    ``--set``; ``out_dir``: exact run folder (else a new one under ``outputs.directory``).
    Raises :class:`~orchestrator.errors.ScenarioError` for setup problems; run failures and
    interruptions are reported in the result (``status``, ``failure``), never raised.
    ``log``: callable for warnings/messages (default: print to stderr unless ``quiet``).
    ``isolate``: run the FMUs in a supervised worker process (the CLI's default; see
    :func:`run_system`); the default here is this process.
    """
    if log is None:
        log = (lambda msg="": None) if quiet else (lambda msg="": print(msg, file=sys.stderr))
    system = setup(path_or_dict, overrides,
                   log=lambda msg="": None if "up to date" in str(msg) else log(msg))
    for w in system.warnings:
        log("warning: " + w)
    return run_system(system, out_dir=out_dir, overwrite=overwrite, quiet=quiet, log=log,
                      postprocess=postprocess, progress=progress, argv=argv, isolate=isolate)
