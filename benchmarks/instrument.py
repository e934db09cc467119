"""Instrumented runs of the orchestrator's master (read-only use: a subclass that wraps the FMI
function pointers of the hot loop and the recorder with timers).

* :func:`run_master` -- one run, returns the loop wall time (instantiation and initialization
  excluded), the in-memory series and the recorder's memory;
* :func:`profile_master` -- the per-call profile: time inside fmi2GetReal / fmi2SetReal /
  fmi2DoStep of the loop, the recording (``Master._sample``: its getReal calls, the CSV line,
  the in-memory copy), and the master's own bookkeeping (the rest of the loop, measured against
  an uninstrumented run of the same system). Inside doStep, the Python side of the FMUs is split
  into the slave wrapper (``PppauvSlave.do_step``: phase and input checks) and the model
  (``_step``: the math), and getReal/setReal into pythonfmu's C glue and the Python method.
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pppauv_cosim.results import recording  # noqa: E402
from pppauv_cosim.execution.slots import _KIND_OF  # noqa: E402
from pppauv_cosim.execution.master import Master  # noqa: E402

_pc = time.perf_counter


class _Acc:
    __slots__ = ("t", "n")

    def __init__(self):
        self.t = 0.0
        self.n = 0


def _timed_c(fn, acc):
    def call(*args):
        t0 = _pc()
        r = fn(*args)
        acc.t += _pc() - t0
        acc.n += 1
        return r
    return call


class TimedMaster(Master):
    """Master whose loop is timed as a whole; optionally every FMI call of the loop too."""

    def __init__(self, *a, instrument=False, **kw):
        super().__init__(*a, **kw)
        self.instrument = instrument
        self.acc = {k: _Acc() for k in ("getReal", "setReal", "doStep", "recording")}
        self.loop_wall = None
        self.loop_cpu = None

    def _instantiate(self):
        super()._instantiate()
        if not self.instrument:
            return
        A = self.acc
        for s in self._ordered:
            s.ins = [(_timed_c(fn, A["setReal"]), vr, n, buf) for fn, vr, n, buf in s.ins]
            s.outs = [(_timed_c(fn, A["getReal"]), vr, n, buf, k) for fn, vr, n, buf, k in s.outs]
            s.do_step = _timed_c(s.do_step, A["doStep"])

    def _sample(self, t):
        if not self.instrument:
            return super()._sample(t)
        t0 = _pc()
        super()._sample(t)
        a = self.acc["recording"]
        a.t += _pc() - t0
        a.n += 1

    def _loop(self, *args):
        for a in self.acc.values():
            a.t, a.n = 0.0, 0
        for a in _PY_ACC.values():
            a.t, a.n = 0.0, 0
        c0 = time.process_time()
        t0 = _pc()
        super()._loop(*args)
        self.loop_wall = _pc() - t0
        self.loop_cpu = time.process_time() - c0


def make_recorder(system, folder=None):
    folder = Path(folder or tempfile.mkdtemp(prefix="pppauv-bench-"))
    kinds = [_KIND_OF[s.var.type] for s in system.signals]
    n_rows = system.simulation.n_steps // system.simulation.record_every + 2
    return recording.TimeseriesRecorder(folder, system.signal_names, kinds, expected_rows=n_rows,
                                        fmt="csv")


def algorithm_for(system, compiled=False):
    """None (the master's default) or the compiled algorithm of pppauv_cosim.execution.fastloop."""
    if not compiled:
        return None
    from pppauv_cosim.execution import fastloop

    return fastloop.compiled(system.simulation.algorithm)


def run_master(system, instrument=False, record=True, folder=None, compiled=False):
    """Run ``system`` with the orchestrator's master. Returns (master, recorder or None)."""
    rec = make_recorder(system, folder) if record else None
    m = TimedMaster(system, recorder=rec, instrument=instrument,
                    algorithm=algorithm_for(system, compiled))
    try:
        m.run()
    finally:
        if rec is not None:
            rec.close()
    return m, rec


# ---------------------------------------------------------------------------------------------
# Python side of the FMUs (the slave classes that pythonfmu loaded into this process)

_PY_ACC = {k: _Acc() for k in ("py_get_real", "py_set_real", "py_do_step", "py_model_step")}
_PATCHED: list = []


def _timed_py(fn, acc):
    def method(self, *args):
        t0 = _pc()
        r = fn(self, *args)
        acc.t += _pc() - t0
        acc.n += 1
        return r
    method.__wrapped__ = fn
    return method


def patch_slaves():
    """Wrap get_real/set_real/do_step of every loaded PppauvSlave class and _step of its
    subclasses (class attributes: pythonfmu calls them by name). Idempotent; undo with
    :func:`unpatch_slaves`."""
    seen = set()
    for name, mod in list(sys.modules.items()):
        if not name.startswith("pppauv_fmu_base") or mod is None:
            continue
        base = getattr(mod, "PppauvSlave", None)
        if base is None or base in seen:
            continue
        seen.add(base)
        for attr, key in (("get_real", "py_get_real"), ("set_real", "py_set_real"),
                          ("do_step", "py_do_step")):
            orig = base.__dict__[attr]
            if getattr(orig, "__wrapped__", None) is None:
                setattr(base, attr, _timed_py(orig, _PY_ACC[key]))
                _PATCHED.append((base, attr, orig))
        for sub in base.__subclasses__():
            orig = sub.__dict__.get("_step")
            if orig is not None and getattr(orig, "__wrapped__", None) is None:
                setattr(sub, "_step", _timed_py(orig, _PY_ACC["py_model_step"]))
                _PATCHED.append((sub, "_step", orig))
    return bool(seen)


def unpatch_slaves():
    while _PATCHED:
        cls, attr, orig = _PATCHED.pop()
        setattr(cls, attr, orig)


def profile_master(system, repeat_plain: int = 1):
    """Per-call profile of one run of ``system``.

    Returns a dict: ``plain`` loop wall time (uninstrumented, best of ``repeat_plain``),
    ``instrumented`` loop wall time, and per item (seconds, calls): getReal, setReal, doStep,
    recording, plus the Python-side split py_get_real, py_set_real, py_do_step, py_model_step,
    and ``bookkeeping`` = plain - (getReal + setReal + doStep + recording).
    """
    plain = []
    for _ in range(repeat_plain):
        m, _ = run_master(system, instrument=False)
        plain.append(m.loop_wall)
    # run A: the FMI calls of the loop and the recording timed from the master's side
    ma, _ = run_master(system, instrument=True)
    # run B: the Python methods of the slaves timed (the slave classes exist once an FMU of
    # this build was instantiated, i.e. after the runs above)
    patch_slaves()
    try:
        mb, _ = run_master(system, instrument=False)
    finally:
        unpatch_slaves()
    out = {"plain": min(plain), "instrumented": ma.loop_wall, "instrumented_py": mb.loop_wall}
    for k, a in ma.acc.items():
        out[k] = (a.t, a.n)
    for k, a in _PY_ACC.items():
        out[k] = (a.t, a.n)
    fmi = sum(out[k][0] for k in ("getReal", "setReal", "doStep", "recording"))
    out["bookkeeping"] = (max(0.0, out["plain"] - fmi), 0)
    return out


# ---------------------------------------------------------------------------------------------
# the master alone: every FMI call of the loop replaced by a C function that returns fmi2OK

_NOOP_C = r"""
#include <stddef.h>
int fmi_noop_values(void *c, const unsigned int *vr, size_t n, void *v)
{ (void)c; (void)vr; (void)n; (void)v; return 0; }
int fmi_noop_dostep(void *c, double t, double h, int flag)
{ (void)c; (void)t; (void)h; (void)flag; return 0; }
"""
_NOOP_LIB: list = []


def _noop_lib():
    """(values_fn_factory, dostep_fn) built from a tiny C library (gcc), else Python no-ops."""
    if _NOOP_LIB:
        return _NOOP_LIB[0]
    import ctypes
    import shutil
    import subprocess

    lib = None
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc:
        d = Path(tempfile.mkdtemp(prefix="pppauv-noop-"))
        (d / "noop.c").write_text(_NOOP_C)
        r = subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", str(d / "libnoop.so"),
                            str(d / "noop.c")], capture_output=True)
        if r.returncode == 0:
            lib = ctypes.CDLL(str(d / "libnoop.so"))
    _NOOP_LIB.append(lib)
    return lib


def _c_like(template, cfn):
    """A ctypes function pointer to ``cfn`` with the argtypes/restype of ``template``."""
    import ctypes

    proto = ctypes.CFUNCTYPE(template.restype, *template.argtypes)
    return proto(ctypes.cast(cfn, ctypes.c_void_p).value)


class NoopMaster(TimedMaster):
    """Instantiates and initializes the real FMUs, then runs the loop with every FMI call (the
    loop's and the recording's) replaced by a C no-op with the same ctypes signature: what is
    left is the master's own Python work plus the ctypes call overhead."""

    def _loop(self, *args):
        lib = _noop_lib()
        saved = []
        for s in self._ordered:
            saved.append((s, s.ins, s.outs, s.do_step))
            if lib is not None:
                s.ins = [(_c_like(fn, lib.fmi_noop_values), vr, n, buf) for fn, vr, n, buf in s.ins]
                s.outs = [(_c_like(fn, lib.fmi_noop_values), vr, n, buf, k)
                          for fn, vr, n, buf, k in s.outs]
                s.do_step = _c_like(s.do_step, lib.fmi_noop_dostep)
            else:
                s.ins = [((lambda *a: 0), vr, n, buf) for fn, vr, n, buf in s.ins]
                s.outs = [((lambda *a: 0), vr, n, buf, k) for fn, vr, n, buf, k in s.outs]
                s.do_step = lambda *a: 0
        rec_saved = self._rec_calls
        if lib is not None:
            self._rec_calls = [(s, _c_like(fn, lib.fmi_noop_values), vr, n, buf, k)
                               for s, fn, vr, n, buf, k in rec_saved]
        else:
            self._rec_calls = [(s, (lambda *a: 0), vr, n, buf, k)
                               for s, fn, vr, n, buf, k in rec_saved]
        self.noop_kind = "C no-op via ctypes" if lib is not None else "Python no-op"
        try:
            super()._loop(*args)
        finally:
            for s, ins, outs, ds in saved:
                s.ins, s.outs, s.do_step = ins, outs, ds
            self._rec_calls = rec_saved


def run_noop_master(system, record=True, compiled=False):
    rec = make_recorder(system) if record else None
    m = NoopMaster(system, recorder=rec, algorithm=algorithm_for(system, compiled))
    try:
        m.run()
    finally:
        if rec is not None:
            rec.close()
    return m
