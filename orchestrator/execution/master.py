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
  updated as the run goes; in a worker process (:mod:`pppauv_cosim.execution.supervisor`) it lives in
  shared memory and the supervisor watches it for timeouts and names the block a crash hit.

The hot loop calls the FMI functions through fmpy's ctypes function pointers with value-reference
and value arrays built once (no per-step dict lookups or ctypes allocations).

May import: errors, limits, setup, execution.{slots,heartbeat,algorithms,observers}."""
from __future__ import annotations

import math
import os
import signal
import time
import traceback
from operator import itemgetter

from ..errors import RunFailure
from ..setup.system import System

from .algorithms import ALGORITHMS, Algorithm, _pull_inputs, _read_outputs, _split_links
from .heartbeat import INST_PACING, HB_INST, HB_PHASE, HB_ROWS, HB_STEP, HB_STOP, HB_STOP_SIG, HB_TIME, PHASE_GROUP, STOP_INTERRUPT, STOP_SIGNAL, STOP_SIGNALS, STOP_TIMEOUT, _PHASE_CODE, SignalScope, new_heartbeat
from . import derivatives
from .observers import Observer
from .slots import (Slot, _ACTIVE, _KIND_OF, _NonFinite, _StepFail, _shared_callbacks, check_status,
                    extracted_dir, step_timeout_failure, timeout_failure, watch_fmpy_calls)

# ----------------------------------------------------------------------------------------------
# master


class _Interrupt(SignalScope):
    """SIGINT/SIGTERM/SIGHUP -> a stop request in the heartbeat, checked once per macro step (never
    interrupts an FMU call). A second SIGINT raises KeyboardInterrupt (in-process only)."""

    def __init__(self, beat=None, signals=STOP_SIGNALS):
        super().__init__(signals)
        self.flag = beat if beat is not None else new_heartbeat()
        self.signame = None

    def _handler(self, signum, frame):
        if self.flag[HB_STOP] and signum == signal.SIGINT:
            raise KeyboardInterrupt   # second Ctrl-C: stop now
        self.signame = signal.Signals(signum).name
        self.flag[HB_STOP_SIG] = signum
        self.flag[HB_STOP] = STOP_SIGNAL


def _bounded_text(raw) -> str:
    """An FMU's message (bytes) as text within ``MAX_MESSAGE_CHARS`` (then a note)."""
    from .. import limits

    if not raw:
        return ""
    n = limits.get("MAX_MESSAGE_CHARS")
    if n and len(raw) > n:
        head = raw[:n].decode("utf-8", "replace")[:n]
        return head + (f" [... cut: {len(raw)} bytes in all; "
                       f"{limits.describe('MAX_MESSAGE_CHARS')}]")
    return raw.decode("utf-8", "replace")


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
    """Runs a checked :class:`~pppauv_cosim.setup.system.System`. ``recorder`` gets ``write(t, row)``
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
        # scenario events (a manipulator, execution.events) and real-time pacing (execution.pacing)
        self.events = None
        if getattr(system, "events", None):
            from .events import EventManipulator
            self.events = EventManipulator(system.events)
        self.pacer = None
        if getattr(sim, "real_time", 0.0):
            from .pacing import Pacer
            self.pacer = Pacer(sim.real_time, sim.start, warn=self.log,
                               stop=lambda: self.beat[HB_STOP] != 0)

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
            n = name[:200].decode("utf-8", "replace") if name else "?"
            msg = _bounded_text(message)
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

    def _callbacks_for(self, fi, plain):
        """The struct for an instance of ``fi``: printf arguments of its messages expanded in
        C (the compiled loop's library) unless it passes text as the format (pythonfmu) or
        there is no C compiler."""
        from .slots import expanding_callbacks, passes_text_as_format

        if passes_text_as_format(fi) or plain is not _shared_callbacks() \
                or not str(getattr(fi, "fmi_version", "2.0")).startswith("2"):
            return plain                     # (FMI 3.0 messages are text, not formats)
        try:
            from . import cloop

            return expanding_callbacks(cloop.library())
        except Exception:
            return plain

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
                ds.add_in(k, c.dst_var.vr, c.dst_var.name)
            b, c1 = a + len(conns), c0 + len(conns)
            gains = [c.gain for c in conns]
            offs = [c.offset for c in conns]
            trivial = all(g == 1.0 for g in gains) and all(o == 0.0 for o in offs)
            self._link_specs.append((snap, ds, k, c0, c1, ss, a, b, None if trivial else gains,
                                     None if trivial else offs))

    def _instantiate(self):
        from .fmu_slaves import slave_class    # FMU2Slave (its function table built once per
                                               # process) or the FMI 3.0 adapter FMU3Slave

        cb = self._make_callbacks()
        stop = self.t0 + self.n_steps * self.h
        for s in self._ordered:
            fi = s.inst.fmu
            self._phase = ("instantiate", s)
            fmu = slave_class(fi.fmi_version)(guid=fi.guid, unzipDirectory=extracted_dir(fi),
                                              modelIdentifier=fi.model_identifier,
                                              instanceName=s.name)
            watch_fmpy_calls(fmu, s, lambda: self.time)   # fmi2Warning of setup calls logged
            try:
                fmu.instantiate(visible=False, callbacks=self._callbacks_for(fi, cb),
                                loggingOn=True)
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
            if st:
                check_status(s, "fmi2Get* (recording)", st, t)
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
            derivatives.install(self)
            for ob in self.observers:
                ob.start(self)
            self._phase = ("reading outputs after initialization", None)
            self._sample(self.t0)
            self._phase = ("run", None)
            self._loop(interrupt, timeout, wall0)
        except _StepFail as e:
            from .fmu_slaves import call_name

            e.slot.healthy = False
            tt = e.t if e.t is not None else self.time
            func = call_name(e.slot.fmu, e.func)      # fmi3DoStep for an FMI 3.0 instance
            failure = RunFailure(
                f"{e.slot.name} ({e.slot.inst.model_name}): {func} returned status "
                f"{_status_name(e.status)} at t = {tt!r}" + _last_log(e.slot),
                time=tt, fmi_status=e.status, kind="fmi_status",
                phase=PHASE_GROUP.get(self._phase[0], self._phase[0]), step=self.steps_done,
                how={"call": func, "fmi_status": _status_name(e.status)},
                **self._slot_fields(e.slot))
        except _NonFinite as e:
            te = self.t0 if e.t is None else e.t       # None: during initialization
            failure = RunFailure(
                f"{e.slot.name}.{e.var} is {e.value!r} at t = {te!r} (non-finite {e.what}"
                + (", not set" if e.what == "input" else "") + ")",
                variable=e.var, time=te, value=e.value, kind="non_finite",
                phase=PHASE_GROUP.get(self._phase[0], self._phase[0]), step=self.steps_done,
                how={"value": repr(e.value), "direction": e.what}, **self._slot_fields(e.slot))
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
            return timeout_failure(self.system.simulation.timeout, t)
        if code == STOP_INTERRUPT:
            return RunFailure(f"interrupted ({signame or 'signal'} to the supervisor) at t = {t!r}",
                              status="interrupted", time=t, kind="interrupted",
                              how={"signal": signame})
        signame = (interrupt.signame if interrupt is not None else None) or signame or "signal"
        return RunFailure(f"interrupted ({signame}) at t = {t!r}", status="interrupted", time=t,
                          kind="interrupted", how={"signal": signame})

    def _loop(self, interrupt, timeout, wall0):
        from . import cloop    # the compiled loop (simulation.master), when it supports the system
        if cloop.take_over(self, interrupt, timeout, wall0):
            return
        step = self.algorithm.step
        self.algorithm.bind(self)
        t0, h, n = self.t0, self.h, self.n_steps
        rec = self.record_every
        beat = self.beat
        st_to = self.step_timeout
        clock = time.perf_counter
        progress = [ob for ob in self.observers if type(ob).progress is not Observer.progress]
        stepping = [ob.step for ob in self.observers if type(ob).step is not Observer.step]
        pstride = max(1, n // 500)
        next_rec = rec
        next_prog = pstride
        c0 = 0.0
        events = self.events
        ev_next = events.bind(self) if events is not None else -1
        pace = self.pacer
        if pace is not None:
            pace.start()
        for m in range(n):
            t = t0 + m * h
            if beat[HB_STOP]:
                raise self._stop_requested(interrupt, t)
            self.time = t
            beat[HB_STEP] = m
            beat[HB_TIME] = t
            if st_to:
                c0 = clock()
            if m == ev_next:
                ev_next = events.fire(m, t)
            step(m, t)
            m1 = m + 1
            self.steps_done = m1
            for ob_step in stepping:
                ob_step(t0 + m1 * h)
            if m1 == next_rec or m1 == n:
                tn = t0 + m1 * h
                self.time = tn
                self._sample(tn)
                next_rec += rec
                if timeout and clock() - wall0 > timeout:
                    raise timeout_failure(timeout, tn)
            if st_to:
                took = clock() - c0
                if took > st_to:
                    raise step_timeout_failure(m, t, took, st_to)
            if m1 == next_prog:
                next_prog += pstride
                for ob in progress:
                    ob.progress(m1)
            if pace is not None:
                beat[HB_INST] = INST_PACING      # waiting for the clock, no FMU is called
                pace(t0 + m1 * h)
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


