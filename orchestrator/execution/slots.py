"""Execution: the runtime of one FMU instance (:class:`Slot`): the per-process extraction cache of FMU
files, the one FMI callback structure of the process, the prebuilt ctypes call lists of the hot
loop and the failures a call can raise (:class:`_StepFail`, :class:`_NonFinite`).

May import: errors, scratch, setup (the checked system), execution.heartbeat; fmpy."""
from __future__ import annotations

import os
from collections import deque



# ----------------------------------------------------------------------------------------------
# extraction cache

_EXTRACTED: dict = {}   # sha256 -> folder
_EXTRACT_ROOT: list = []
EXTRACT_PREFIX = "pppauv-cosim-fmus-"


def runtime_member(name: str, platform: str) -> bool:
    """Whether an FMU member is needed to run it on ``platform`` (fmpy's, e.g. ``linux64``):
    modelDescription.xml, ``resources/`` and ``binaries/<platform>/``; not the binaries of other
    platforms, ``sources/`` or ``documentation/`` (for the native FMUs two thirds of the bytes)."""
    return (name == "modelDescription.xml" or name.startswith("resources/")
            or name.startswith(f"binaries/{platform}/"))


def extracted_dir(fmu) -> str:
    """Folder with the extracted FMU (one per FMU file content, kept for the process), extracted
    by :func:`pppauv_cosim.setup.archives.safe_extract` (every member checked, unsafe ones
    refused; the members a run on this platform needs written, :func:`runtime_member`)."""
    d = _EXTRACTED.get(fmu.sha256)
    if d is not None and os.path.isdir(d):
        return d
    import fmpy

    from ..setup.archives import safe_extract

    if not _EXTRACT_ROOT:      # private to this process (mkdtemp: 0700), never shared; the
        from ..scratch import private_dir     # folders of processes that were killed go

        _EXTRACT_ROOT.append(private_dir(EXTRACT_PREFIX))
    d = os.path.join(_EXTRACT_ROOT[0], f"{fmu.model_identifier}-{fmu.sha256[:16]}")
    if not os.path.isdir(d):
        # the members are checked again (the file may have changed); FMI 2.0 and FMI 3.0
        # binaries folders (linux64, x86_64-linux)
        plats = (fmpy.platform, fmpy.platform_tuple)
        safe_extract(fmu.path, d, members=lambda n: any(runtime_member(n, p) for p in plats))
    _EXTRACTED[fmu.sha256] = d
    return d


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
    fmpy's default callbacks) then calls. Messages arrive as the FMU passed them (printf
    arguments not expanded): the struct of the FMUs that pass their text as the format
    (pythonfmu); the others get :func:`expanding_callbacks`."""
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


_EXPANDING: list = []     # the struct whose logger expands printf arguments, and its sink


def expanding_callbacks(lib):
    """A second never-freed callbacks struct whose logger is ``lib.cl_log_message`` (the
    compiled loop's variadic logger: the message is a printf format as FMI 2.0 says, expanded in
    C, then :func:`_dispatch_log`). Not for FMUs that pass arbitrary text as the format
    (pythonfmu: a ``%s`` in a Python message would read an argument that is not there)."""
    if not _EXPANDING:
        import ctypes

        from fmpy.fmi2 import fmi2CallbackLoggerTYPE

        plain = _shared_callbacks()
        sink = fmi2CallbackLoggerTYPE(_dispatch_log)
        lib.cl_set_log_sink.argtypes = [fmi2CallbackLoggerTYPE]
        lib.cl_set_log_sink.restype = None
        lib.cl_set_log_sink(sink)
        cb = type(plain)()
        cb.logger = ctypes.cast(lib.cl_log_message, fmi2CallbackLoggerTYPE)
        cb.allocateMemory = plain.allocateMemory
        cb.freeMemory = plain.freeMemory
        cb.componentEnvironment = None
        _EXPANDING.extend([cb, sink])
    return _EXPANDING[0]


def passes_text_as_format(fmu_info) -> bool:
    """FMUs whose logger calls pass the message text itself as the format (pythonfmu)."""
    return str(getattr(fmu_info, "generation_tool", "") or "").startswith("PythonFMU")


class _StepFail(Exception):
    """Internal: an FMI call returned > fmi2Warning."""

    def __init__(self, slot, func, status, t):
        self.slot, self.func, self.status, self.t = slot, func, status, t


#: FMI Warning statuses of one (instance, call) logged line by line; later ones only counted
WARNINGS_LOGGED = 10


def check_status(slot, func, status, t):
    """An FMI call returned ``status`` != fmi2OK: > fmi2Warning fails the run (:class:`_StepFail`);
    fmi2Warning is counted on the slot (``slot.fmi_warnings[func]``) and logged with the
    instance, the call and the time (fmu_messages.log; the first ones of each call)."""
    if status > 1:
        raise _StepFail(slot, func, status, t)
    fmi3 = getattr(slot.fmu, "fmi_version", 2) == 3
    if fmi3:
        from .fmu_slaves import call_name
        func = call_name(slot.fmu, func)
    w = slot.fmi_warnings
    n = w.get(func, 0) + 1
    w[func] = n
    if n == 1:
        slot.first_warning.setdefault(func, t)
    if n <= WARNINGS_LOGGED:
        line = (f"[WARNING] {func} returned {'fmi3' if fmi3 else 'fmi2'}Warning at t = {t!r}" +
                (" (later ones are only counted)" if n == WARNINGS_LOGGED else ""))
        slot.log.append(line)
        if _ACTIVE and _ACTIVE[-1].message_sink is not None:
            try:
                _ACTIVE[-1].message_sink(slot.name, line)
            except Exception:
                pass


def watch_fmpy_calls(fmu, slot, now) -> None:
    """The calls made through fmpy's wrappers (setup, initialization, shutdown; the loop calls
    the function pointers directly): an fmi2Warning they return is handled by
    :func:`check_status` like one in the loop (``now()`` gives the time). fmpy itself raises for
    > fmi2Warning and ignores a warning."""
    import ctypes

    fmu = getattr(fmu, "fmu3", fmu)     # an FMI 3.0 slave: fmpy's FMU3Slave inside the adapter
    orig = fmu._call
    funcs = fmu._functions

    def call(fname, *args):
        res = orig(fname, *args)
        if res == 1 and getattr(funcs.get(fname), "restype", None) is ctypes.c_int:
            check_status(slot, fname, 1, now())
        return res

    fmu._call = call


def warning_summary(slots) -> tuple:
    """(``{instance: {call: count}}``, one-line messages) of the fmi2Warning statuses seen."""
    counts, lines = {}, []
    for s in slots:
        if s.fmi_warnings:
            counts[s.name] = dict(s.fmi_warnings)
            for func, n in s.fmi_warnings.items():
                lines.append(f"{s.name} ({s.inst.model_name}): {func} returned fmi2Warning "
                             f"{n} time{'s' if n != 1 else ''} (first at t = "
                             f"{s.first_warning.get(func)!r}); see fmu_messages.log")
    return counts, lines


class _NonFinite(Exception):
    """A non-finite Real ``var`` of ``slot`` at ``t``: an output read, or an ``input`` about to
    be set (a connection's gain/offset or a scenario event made it overflow)."""

    def __init__(self, slot, var, value, t, what="output"):
        self.slot, self.var, self.value, self.t, self.what = slot, var, value, t, what


def timeout_failure(limit, t):
    """The failure of a run past ``simulation.timeout`` (the Python master and the C loop)."""
    from ..errors import RunFailure

    return RunFailure(f"timeout: the run took longer than simulation.timeout = {limit} s of "
                      f"wall time (t = {t!r})", time=t, kind="timeout", how={"limit_s": limit})


def step_timeout_failure(m, t, took, limit):
    """The failure of macro step ``m`` past ``simulation.step_timeout`` (both loops)."""
    from ..errors import RunFailure

    return RunFailure(f"step_timeout: macro step {m} (t = {t!r}) took {took:.3g} s of wall time, "
                      f"more than simulation.step_timeout = {limit} s", time=t,
                      kind="step_timeout", how={"limit_s": limit, "took_s": took})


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
        self.fmi_warnings = {}   # call -> number of fmi2Warning statuses (check_status)
        self.first_warning = {}  # call -> time of the first
        # per kind: vr list (python) built during wiring; arrays after finalize()
        self._out = {"R": [], "I": [], "B": []}
        self._out_names = {"R": [], "I": [], "B": []}
        self._in = {"R": [], "I": [], "B": []}
        self._in_names = {"R": [], "I": [], "B": []}
        self.links = []          # feedthrough links: (dst_buf, c, d, src_buf, a, b, gains, offsets)
        self.snap_links = []     # snapshot links (read at the start of the macro step)
        self.outs = []           # (fn, vr_arr, n, buf, kind)
        self.ins = []            # (fn, vr_arr, n, buf)
        self.rbuf = None         # Real output buffer (for the finite check)
        self.rnames = []
        self.ribuf = None        # Real input buffer (checked before every set)
        self.rinames = []
        self.out_bufs = {}
        self.in_bufs = {}
        self.do_step = None
        self.h = 0.0
        self.manip = None        # scenario events: hook(slot, t) before the inputs are set

    # wiring ---------------------------------------------------------------------------------
    def add_out(self, kind, vr, name) -> int:
        self._out[kind].append(vr)
        self._out_names[kind].append(name)
        return len(self._out[kind]) - 1

    def add_in(self, kind, vr, name=None) -> int:
        self._in[kind].append(vr)
        self._in_names[kind].append(name if name is not None else f"vr {vr}")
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
        if self._in["R"]:
            self.ribuf = self.in_bufs["R"]
            self.rinames = list(self._in_names["R"])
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


