"""Execution: the compiled master loop (issue 10 item 5) -- ``cloop.c`` through ctypes.

:func:`take_over` is the hook of :meth:`pppauv_cosim.execution.master.Master._loop`: when the
system is supported (below) and ``simulation.master`` is ``"auto"`` (default) or ``"compiled"``,
it runs the whole fixed-step loop in C and returns True; else False and the Python loop (the
reference) runs. The C loop makes the FMI calls of :class:`~.algorithms.GaussSeidel` /
:class:`~.algorithms.Jacobi` and :meth:`Master._sample` in the same order on the master's own
ctypes buffers, with the same floating-point operations on the connections (``x * gain +
offset``, no fused multiply-add), so timeseries.csv is byte-identical to the Python master's
(tests/test_cloop.py). Failures come back to Python as the master's own exceptions
(:class:`~.slots._StepFail`, :class:`~.slots._NonFinite`, :class:`~pppauv_cosim.errors.RunFailure`
for a stop request or a slow step), so ``status.json`` names block, call and time as before; the
heartbeat (HB_STEP, HB_TIME, HB_INST, HB_ROWS) is written by the C code into the same array (the
worker's shared mmap), so the supervisor's step_timeout and crash reports work unchanged.

Recording: the C code puts each row into a numeric buffer and its CSV line (``repr`` of every
value: for normal 2^-16 <= |x| < 2^50 its own exact shortest-digits code, else CPython's
``PyOS_double_to_string``, the function behind ``repr(float)``, called with the GIL taken; a
value whose bits did not change since the last row reuses its text) into a text buffer; Python
drains both after each call into the recorder
(:meth:`~pppauv_cosim.results.recording.TimeseriesRecorder.write_block`). A worker process
(``flush_seconds = 0``: every row handed to the OS at once) gets one call per output row; in
process up to :data:`ROWS_PER_CALL` rows per call. Another recorder gets ``write(t, row)`` per row.

Supported: every FMI function of the loop and the recording a ctypes function pointer (fmpy's
FMU2Slave) or a call of an FMI 3.0 instance (execution.fmu_slaves.FMU3Slave: cloop.c's cl3_*
functions make it, with a cl_fmi3 record as the component), Real/Integer/Boolean links (gain/offset on Real ones), any ``rate``, Gauss–Seidel and
Jacobi, observers with ``sample``/``progress``, FMI input derivatives (issue 12: the groups of
:func:`~.derivatives.install`, read and set in C at the moments and in the order of its wrappers,
which the C loop bypasses). Not supported, so the Python loop runs: a replaced or wrapped
algorithm (e.g. fastloop's, or instrumented function pointers), scenario events and real-time
pacing (issue 15), an observer called after every macro step that does not describe its reads
(``step_tap``, below) or more than one, no C compiler (a one-line note, then the Python loop).

Step observers (results.online_metrics, attached to post-processed runs): an observer with
``step_tap()`` gives its per-step reads as data -- getter calls, the addresses of the values it
copies, its row block -- and the C loop fills the block after every macro step (before the
sample, where Master._loop calls ``step``), returning to Python only when the block is full or
at a step the observer asks for (``tap_threshold``: a window edge, where it reads counters);
there ``tap_rows(nrow, t)`` does the rest of ``step``. A failing getter stops the observer as
in ``step`` (``tap_failed``), never the run.

The library is compiled on first use with the C compiler of :mod:`pppauv_cosim.fmus.platforms`
(the flags of the native FMUs: ``-ffp-contract=off``) into the user cache (``cloop/``) named by the
SHA-256 of cloop.c and the flags, and reused while that hash holds.

May import: execution.{algorithms,heartbeat,slots,observers}, errors, fmus.platforms, fmus.sources.
"""
from __future__ import annotations

import ctypes
import hashlib
import math
import os
import time
from pathlib import Path

from . import algorithms as _alg
from . import derivatives
from .heartbeat import HB_INST, HB_ROWS, HB_STEP, HB_STOP, HB_TIME
from .observers import Observer
from .slots import _NonFinite, _StepFail, step_timeout_failure, timeout_failure

SOURCE = Path(__file__).with_name("cloop.c")
CHOICES = ("auto", "python", "compiled")
#: rows per C call in process (a worker process: 1, so every row reaches the OS at once)
ROWS_PER_CALL = 64
#: macro steps per C call at most (Python signal handlers and timeouts run between calls)
STEPS_PER_CALL = 4096
#: the text buffer per row: ``repr`` of a double is at most 24 characters, an int 11
_CHARS_PER_VALUE = 26

_c_int, _c_double, _c_void_p, _c_size_t, _c_ll = (ctypes.c_int, ctypes.c_double, ctypes.c_void_p,
                                                  ctypes.c_size_t, ctypes.c_longlong)


class _IO(ctypes.Structure):
    _fields_ = [("fn", _c_void_p), ("comp", _c_void_p), ("vr", _c_void_p), ("n", _c_size_t),
                ("buf", _c_void_p), ("kind", _c_int), ("slot", _c_int)]


class _Fmi3(ctypes.Structure):
    """cloop.c's cl_fmi3: the component the cl3_* functions get for an FMI 3.0 instance."""
    _fields_ = [("inst", _c_void_p), ("get_float64", _c_void_p), ("set_float64", _c_void_p),
                ("get_int32", _c_void_p), ("set_int32", _c_void_p), ("get_boolean", _c_void_p),
                ("set_boolean", _c_void_p), ("get_output_derivatives", _c_void_p),
                ("do_step", _c_void_p)]


class _Link(ctypes.Structure):
    _fields_ = [("dst", _c_void_p), ("src", _c_void_p), ("n", _c_size_t), ("elem", _c_int),
                ("gain", _c_void_p), ("offset", _c_void_p)]


class _Slot(ctypes.Structure):
    _fields_ = [("comp", _c_void_p), ("do_step", _c_void_p), ("rate", _c_ll), ("h", _c_double),
                ("index", _c_double), ("in0", _c_int), ("in1", _c_int), ("out0", _c_int),
                ("out1", _c_int), ("rbuf", _c_void_p), ("rn", _c_int), ("sn0", _c_int),
                ("sn1", _c_int), ("ft0", _c_int), ("ft1", _c_int), ("al0", _c_int),
                ("al1", _c_int), ("dv0", _c_int), ("dv1", _c_int)]


class _Deriv(ctypes.Structure):
    _fields_ = [("get", _c_void_p), ("scomp", _c_void_p), ("svr", _c_void_p), ("set", _c_void_p),
                ("dcomp", _c_void_p), ("dvr", _c_void_p), ("n", _c_size_t), ("order", _c_void_p),
                ("sbuf", _c_void_p), ("dbuf", _c_void_p), ("gain", _c_void_p), ("src", _c_int),
                ("dst", _c_int), ("at_start", _c_int), ("pad", _c_int)]


class _Ctx(ctypes.Structure):
    _fields_ = [("nslots", _c_int), ("slots", _c_void_p), ("io", _c_void_p), ("links", _c_void_p),
                ("jacobi", _c_int), ("t0", _c_double), ("h", _c_double), ("n_steps", _c_ll),
                ("rec_every", _c_ll), ("beat", _c_void_p), ("hb_step", _c_int),
                ("hb_time", _c_int), ("hb_inst", _c_int), ("hb_rows", _c_int),
                ("hb_stop", _c_int), ("step_timeout", _c_double), ("nrec", _c_int),
                ("rec", _c_void_p), ("nconcat", _c_int), ("concat", _c_void_p),
                ("nsig", _c_int), ("perm", _c_void_p), ("sig_kind", _c_void_p),
                ("rows", _c_void_p), ("rows_cap", _c_int), ("text", _c_void_p),
                ("text_cap", _c_size_t), ("fmt", _c_void_p), ("pyfree", _c_void_p),
                ("gil_ensure", _c_void_p), ("gil_release", _c_void_p),
                ("rows_total", _c_double), ("last_bits", _c_void_p), ("last_text", _c_void_p),
                ("nderiv", _c_int), ("deriv", _c_void_p), ("nstart", _c_int),
                ("dstart", _c_void_p), ("dtgt", _c_void_p), ("tap_on", _c_int),
                ("ntap", _c_int), ("tap_io", _c_void_p), ("tap_ncol", _c_int),
                ("tap_src", _c_void_p), ("tap_block", _c_void_p), ("tap_t", _c_void_p),
                ("tap_cap", _c_int), ("tap_nrow", _c_int), ("tap_stop_m", _c_ll),
                ("tap_status", _c_int), ("tap_slot", _c_int)]


class _Result(ctypes.Structure):
    _fields_ = [("code", _c_int), ("slot", _c_int), ("call", _c_int), ("kind", _c_int),
                ("status", _c_int), ("var", _c_int), ("t", _c_double), ("value", _c_double),
                ("took", _c_double), ("m", _c_ll), ("m_done", _c_ll), ("rows", _c_int),
                ("pad", _c_int), ("text_len", _c_size_t)]


(CL_OK, CL_STOP, CL_FMI, CL_NONFINITE, CL_NONFINITE_REC, CL_STEP_TIMEOUT, CL_TEXT_FULL,
 CL_NONFINITE_IN) = range(8)
_KIND = {"R": 0, "I": 1, "B": 2}
_GET_OF_KIND = {code: _alg.GET_NAMES[k] for k, code in _KIND.items()}

_LIB: dict = {}          # "lib" -> ctypes.CDLL, or "error" -> why not


class Unavailable(RuntimeError):
    """The C loop cannot be built here (one-line reason)."""


def _build_folder() -> Path:
    """Where the compiled loop is cached: ``$PPPAUV_CLOOP_DIR``, else the user cache folder
    (``platformdirs.user_cache_dir("pppauv-cosim")/cloop``) -- not build/, which holds FMUs only."""
    env = os.environ.get("PPPAUV_CLOOP_DIR")
    if env:
        return Path(env)
    from platformdirs import user_cache_dir

    return Path(user_cache_dir("pppauv-cosim")) / "cloop"


def library():
    """The compiled loop (ctypes.CDLL), built on first use; raises :class:`Unavailable`."""
    if "lib" in _LIB:
        return _LIB["lib"]
    if "error" in _LIB:
        raise Unavailable(_LIB["error"])
    try:
        lib = _load()
    except Unavailable as exc:
        _LIB["error"] = str(exc)
        raise
    _LIB["lib"] = lib
    return lib


def _load():
    from ..fmus import platforms as P

    try:
        plat = P.host_platform()
        cc = P.find_compiler(plat)
    except P.PlatformError as exc:
        raise Unavailable(str(exc)) from None
    if cc is None:
        raise Unavailable("no C compiler found (gcc; $PPPAUV_CC)")
    p = P.get(plat)
    src = SOURCE.read_bytes()
    key = hashlib.sha256(src + repr((p.flags, P.COMMON_CFLAGS, p.libs, plat)).encode()).hexdigest()
    suffix = ".dll" if plat == "win64" else ".dylib" if plat == "darwin64" else ".so"
    out = _build_folder() / f"cloop-{key[:16]}{suffix}"
    if not out.is_file():
        tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp{suffix}")
        try:
            P.compile_shared([SOURCE], tmp, plat, cc=cc)
            os.replace(tmp, out)
        except (P.PlatformError, OSError) as exc:
            try:
                tmp.unlink()
            except OSError:
                pass
            raise Unavailable(f"compiling {SOURCE.name} failed: "
                              f"{' '.join(str(exc).split())[:300]}") from None
    try:
        lib = ctypes.CDLL(str(out))
    except OSError as exc:
        raise Unavailable(f"cannot load {out}: {exc}") from None
    sizes = (ctypes.c_size_t * 6)()
    lib.cl_sizes(sizes)
    mine = [ctypes.sizeof(c) for c in (_IO, _Link, _Slot, _Ctx, _Result, _Deriv)]
    if list(sizes) != mine:
        raise Unavailable(f"structure sizes differ between cloop.c {list(sizes)} and cloop.py {mine}")
    lib.cl_run.argtypes = [ctypes.POINTER(_Ctx), _c_ll, _c_ll, _c_int, ctypes.POINTER(_Result)]
    lib.cl_run.restype = _c_int
    return lib


# ----------------------------------------------------------------------------------------------
# support


def _addr(fn):
    """The C address of a ctypes function pointer, else None (a Python callable)."""
    if isinstance(fn, ctypes._CFuncPtr):
        return ctypes.cast(fn, _c_void_p).value
    return None


def _callable_in_c(fn) -> bool:
    """A C function pointer, or a call of an FMI 3.0 instance (execution.fmu_slaves.FMU3Slave:
    its FMI 2.0-signature function names the cl3_* function of cloop.c that does it in C)."""
    return _addr(fn) is not None or getattr(fn, "cl3", None) is not None


def unsupported(master) -> str | None:
    """Why the C loop cannot run this master's loop (None: it can)."""
    alg = master.algorithm
    if type(alg) not in (_alg.GaussSeidel, _alg.Jacobi):
        return f"algorithm {type(alg).__name__} is not the default Gauss-Seidel/Jacobi"
    plan = getattr(master, "_derivative_plan", None) or []
    if plan:    # derivatives.install wrapped the step (and the targets' fmi2DoStep): unwrap
        if derivatives.inner_step(alg) is not type(alg).step:
            return "the algorithm's step is wrapped"
        for g in plan:
            if not _callable_in_c(g.get) or not _callable_in_c(g.set):
                return "an FMI input-derivative call is not a C function pointer"
    elif getattr(alg.step, "__func__", None) is not type(alg).step:
        return "the algorithm's step is wrapped"
    if getattr(master, "events", None) is not None:
        return "scenario events are in use"
    if getattr(master, "pacer", None) is not None:
        return "real-time pacing is in use"
    base_step = getattr(Observer, "step", None)
    taps = 0
    for ob in master.observers:
        if getattr(type(ob), "step", None) is not base_step:
            if not callable(getattr(ob, "step_tap", None)) or taps:
                return f"observer {type(ob).__name__} is called after every macro step"
            taps += 1
            tap = ob.step_tap()
            if tap is not None and any(not _callable_in_c(g[1]) for g in tap["gets"]):
                return f"observer {type(ob).__name__}: a getter is not a C function pointer"
    for s in master._ordered:
        if getattr(s, "manip", None) is not None:
            return f"instance {s.name} has an input manipulator"
        if not _callable_in_c(derivatives.inner_do_step(s)):
            return f"instance {s.name}: fmi2DoStep is not a C function pointer"
        for io in list(s.ins) + list(s.outs):
            if not _callable_in_c(io[0]):
                return f"instance {s.name}: an FMI get/set is not a C function pointer"
        for link in s.all_links:
            if link[6] is not None and link[0]._type_ is not ctypes.c_double:
                return f"instance {s.name}: a gain on a non-Real link"
    for call in master._rec_calls:
        if not _callable_in_c(call[1]):
            return "a recording getter is not a C function pointer"
    rec = master.recorder
    if rec is not None and not callable(getattr(rec, "write", None)):
        return "the recorder has no write(t, row)"
    return None


# ----------------------------------------------------------------------------------------------
# the loop


class CompiledLoop:
    """The C loop bound to one master (its slots, buffers, heartbeat and recorder)."""

    def __init__(self, master, lib):
        self.master = master
        self.lib = lib
        self._keep = []
        self._comps: dict = {}
        m = master
        slots = m._ordered
        index = {id(s): i for i, s in enumerate(slots)}
        ios, links, cslots = [], [], []

        def link_of(link):
            dbuf, c, d, sbuf, a, b, g, o = link
            elem = ctypes.sizeof(dbuf._type_)
            L = _Link(dst=ctypes.addressof(dbuf) + c * elem, src=ctypes.addressof(sbuf) + a * elem,
                      n=d - c, elem=elem, gain=None, offset=None)
            if g is not None:
                ga = (ctypes.c_double * len(g))(*[float(x) for x in g])
                oa = (ctypes.c_double * len(o))(*[float(x) for x in o])
                self._keep += [ga, oa]
                L.gain, L.offset = ctypes.addressof(ga), ctypes.addressof(oa)
            return L

        def add_links(lst):
            a = len(links)
            links.extend(link_of(x) for x in lst)
            return a, len(links)

        plan = list(getattr(m, "_derivative_plan", None) or [])
        derivs, dstart, dtgt, dv = [], [], [], {}


        for k, g in enumerate(plan):      # derivatives.install's groups, in its order
            gain = None
            if not g.plain:
                ga = (ctypes.c_double * g.n)(*g.gains)
                self._keep.append(ga)
                gain = ctypes.addressof(ga)
            derivs.append(_Deriv(get=self._fn(g.get), scomp=self._comp(g.src),
                                 svr=ctypes.addressof(g.svr), set=self._fn(g.set),
                                 dcomp=self._comp(g.dst), dvr=ctypes.addressof(g.dvr), n=g.n,
                                 order=ctypes.addressof(g.order), sbuf=ctypes.addressof(g.sbuf),
                                 dbuf=ctypes.addressof(g.dbuf), gain=gain,
                                 src=index[id(g.src)], dst=index[id(g.dst)],
                                 at_start=1 if g.at_start else 0))
            if g.at_start:
                dstart.append(k)
            dv.setdefault(id(g.dst), []).append(k)
        for i, s in enumerate(slots):
            comp = self._comp(s)
            dv0 = len(dtgt)
            dtgt.extend(dv.get(id(s), []))
            in0 = len(ios)
            for fn, vr, n, buf in s.ins:     # kind: the Real inputs are checked before the set
                ios.append(_IO(fn=self._fn(fn), comp=comp, vr=ctypes.addressof(vr), n=n,
                               buf=ctypes.addressof(buf), kind=0 if buf is s.ribuf else 1,
                               slot=i))
            in1 = out0 = len(ios)
            for fn, vr, n, buf, k in s.outs:
                ios.append(_IO(fn=self._fn(fn), comp=comp, vr=ctypes.addressof(vr), n=n,
                               buf=ctypes.addressof(buf), kind=_KIND[k], slot=i))
            out1 = len(ios)
            sn = add_links(s.snap_links)
            ft = add_links(s.links)
            al = add_links(s.all_links)
            rb = s.rbuf
            cslots.append(_Slot(comp=comp, do_step=self._fn(derivatives.inner_do_step(s)),
                                # a rate past the run's steps acts as "step at m = 0 only" in
                                # both loops; clamped so it fits a C long long (never 0)
                                rate=max(1, min(int(s.rate), int(m.system.simulation.n_steps) + 1)),
                                h=s.h,
                                index=float(s.index), in0=in0, in1=in1, out0=out0, out1=out1,
                                rbuf=ctypes.addressof(rb) if rb is not None else None,
                                rn=len(rb) if rb is not None else 0, sn0=sn[0], sn1=sn[1],
                                ft0=ft[0], ft1=ft[1], al0=al[0], al1=al[1], dv0=dv0,
                                dv1=len(dtgt)))
        recs = []
        self.rec_slots = []
        for s, fn, vr, n, buf, k in m._rec_calls:
            comp = self._comp(s)
            recs.append(_IO(fn=self._fn(fn), comp=comp, vr=ctypes.addressof(vr), n=n,
                            buf=ctypes.addressof(buf), kind=_KIND[k], slot=index[id(s)]))
            self.rec_slots.append(s)
        nconcat = sum(r.n for r in recs)
        sigs = m.system.signals
        nsig = len(sigs)
        # signal j -> concat position (Master._build_recording's permutation)
        perm = [0] * nsig
        for pos, j in enumerate(m._rec_order):
            perm[j] = pos
        kinds = []
        for s, fn, vr, n, buf, k in m._rec_calls:
            kinds.extend([_KIND[k]] * n)
        sig_kind = [kinds[perm[j]] for j in range(nsig)]
        self.int_cols = [j for j in range(nsig) if sig_kind[j] != 0]
        rec = m.recorder
        self.block_writer = getattr(rec, "write_block", None) if rec is not None else None
        self.row_writer = rec.write if rec is not None else None
        self.sampling = [ob for ob in m.observers if type(ob).sample is not Observer.sample]
        worker = rec is not None and getattr(rec, "_flush_seconds", 1.0) == 0
        self.rows_max = 1 if worker else ROWS_PER_CALL
        row_chars = (nsig + 1) * _CHARS_PER_VALUE + 2
        self.rows_max = max(1, min(self.rows_max, (4 << 20) // row_chars))
        use_text = self.block_writer is not None
        self._arr = dict(
            slots=(_Slot * max(1, len(cslots)))(*cslots), io=(_IO * max(1, len(ios)))(*ios),
            links=(_Link * max(1, len(links)))(*links), rec=(_IO * max(1, len(recs)))(*recs),
            concat=(ctypes.c_double * max(1, nconcat))(),
            perm=(ctypes.c_int * max(1, nsig))(*perm),
            sig_kind=(ctypes.c_int * max(1, nsig))(*sig_kind),
            rows=(ctypes.c_double * (self.rows_max * (nsig + 1)))(),
            text=ctypes.create_string_buffer(self.rows_max * row_chars if use_text else 1),
            last_bits=(ctypes.c_ulonglong * max(1, nsig))(),
            last_text=ctypes.create_string_buffer(max(1, nsig) * 32),
            deriv=(_Deriv * max(1, len(derivs)))(*derivs),
            dstart=(ctypes.c_int * max(1, len(dstart)))(*dstart),
            dtgt=(ctypes.c_int * max(1, len(dtgt)))(*dtgt))
        A = self._arr
        self.nsig = nsig
        ctx = _Ctx(nslots=len(cslots), slots=ctypes.addressof(A["slots"]),
                   io=ctypes.addressof(A["io"]), links=ctypes.addressof(A["links"]),
                   jacobi=1 if isinstance(m.algorithm, _alg.Jacobi) else 0, t0=m.t0, h=m.h,
                   n_steps=m.n_steps, rec_every=m.record_every,
                   beat=ctypes.addressof(m.beat), hb_step=HB_STEP, hb_time=HB_TIME,
                   hb_inst=HB_INST, hb_rows=HB_ROWS, hb_stop=HB_STOP,
                   step_timeout=float(m.step_timeout or 0.0), nrec=len(recs),
                   rec=ctypes.addressof(A["rec"]), nconcat=nconcat,
                   concat=ctypes.addressof(A["concat"]), nsig=nsig,
                   perm=ctypes.addressof(A["perm"]), sig_kind=ctypes.addressof(A["sig_kind"]),
                   rows=ctypes.addressof(A["rows"]), rows_cap=self.rows_max,
                   text=ctypes.addressof(A["text"]), text_cap=len(A["text"]),
                   rows_total=float(m.rows), last_bits=ctypes.addressof(A["last_bits"]),
                   last_text=ctypes.addressof(A["last_text"]), nderiv=len(derivs),
                   deriv=ctypes.addressof(A["deriv"]), nstart=len(dstart),
                   dstart=ctypes.addressof(A["dstart"]), dtgt=ctypes.addressof(A["dtgt"]))
        if use_text:
            api = ctypes.pythonapi
            ctx.fmt = ctypes.cast(api.PyOS_double_to_string, _c_void_p).value
            ctx.pyfree = ctypes.cast(api.PyMem_Free, _c_void_p).value
            ctx.gil_ensure = ctypes.cast(api.PyGILState_Ensure, _c_void_p).value
            ctx.gil_release = ctypes.cast(api.PyGILState_Release, _c_void_p).value
        self.tap_ob = None
        for ob in m.observers:
            if getattr(type(ob), "step", None) is not getattr(Observer, "step", None):
                tap = ob.step_tap()
                if tap is not None:
                    self._bind_tap(ctx, ob, tap, index)
        self.ctx = ctx
        self.res = _Result()
        import numpy as np

        self._rows_np = np.frombuffer(A["rows"], dtype=np.float64).reshape(self.rows_max, nsig + 1)

    def _comp(self, s):
        """The component the C loop passes for slot ``s``: its fmi2Component, or for an FMI 3.0
        instance a cl_fmi3 record (its fmi3Instance and FMI 3.0 functions)."""
        if id(s) in self._comps:
            return self._comps[id(s)]
        fns = getattr(s.fmu, "fmi3_functions", None)
        if fns is None:
            comp = s.comp if isinstance(s.comp, int) else ctypes.cast(s.comp, _c_void_p).value
        else:
            rec = _Fmi3(inst=ctypes.cast(s.comp, _c_void_p).value,
                        **{k: _addr(f) for k, f in fns.items()})
            self._keep.append(rec)
            comp = ctypes.addressof(rec)
        self._comps[id(s)] = comp
        return comp

    def _fn(self, fn):
        """The C address the loop calls for ``fn``: a ctypes function pointer's, or the cl3_*
        function an FMI 3.0 instance's call names (:func:`_callable_in_c`)."""
        addr = _addr(fn)
        if addr is None and getattr(fn, "cl3", None):
            addr = ctypes.cast(getattr(self.lib, fn.cl3), _c_void_p).value
        return addr

    def _bind_tap(self, ctx, ob, tap, index):
        """A step observer's block (``ob.step_tap()``, results.online_metrics) filled by C."""
        block, tb = tap["block"], tap["t"]
        assert block.flags.c_contiguous and block.dtype.itemsize == 8 and tb.flags.c_contiguous
        gets = []
        self.tap_slots = []
        for s, fn, vr, n, buf in tap["gets"]:
            comp = self._comp(s)
            gets.append(_IO(fn=self._fn(fn), comp=comp, vr=ctypes.addressof(vr), n=n,
                            buf=ctypes.addressof(buf), kind=0, slot=index[id(s)]))
            self.tap_slots.append(s)
        cols = tap["cols"]
        io = (_IO * max(1, len(gets)))(*gets)
        src = (_c_void_p * max(1, len(cols)))(*cols)
        self._keep += [io, src, block, tb]
        ctx.tap_on, ctx.ntap, ctx.tap_io = 1, len(gets), ctypes.addressof(io)
        ctx.tap_ncol, ctx.tap_src = len(cols), ctypes.addressof(src)
        ctx.tap_block, ctx.tap_t = block.ctypes.data, tb.ctypes.data
        ctx.tap_cap, ctx.tap_nrow, ctx.tap_stop_m = int(tap["chunk"]), int(tap["nrow"]), -1
        self.tap_ob = ob

    def _tap_stop(self, mb):
        """The first step m1 > mb whose row time reaches the observer's threshold (-1: none):
        the row time of step m1 is t0 + m1 h, as in Master._loop."""
        thr = self.tap_ob.tap_threshold()
        m = self.master
        if thr is None:
            return -1
        t0, h, n = m.t0, m.h, m.n_steps
        k = max(mb + 1, int(math.ceil((thr - t0) / h)) if math.isfinite(thr) else mb + 1)
        while k > mb + 1 and t0 + (k - 1) * h >= thr:
            k -= 1
        while k <= n and t0 + k * h < thr:
            k += 1
        return k if k <= n else -1

    def _tap_after(self):
        """After a C call: hand the block to the observer (a full block, a window edge)."""
        c, ob = self.ctx, self.tap_ob
        if c.tap_status:
            ob.tap_failed(self.master._ordered[c.tap_slot].name, c.tap_status)
            c.tap_status = 0
            c.tap_on = 0
            return
        if not c.tap_on:
            return
        m = self.master
        new = ob.tap_rows(c.tap_nrow, m.t0 + self.res.m_done * m.h)
        if new is None:
            c.tap_on = 0
        else:
            c.tap_nrow = new

    # draining ------------------------------------------------------------------------------
    def _drain(self):
        r = self.res
        k = r.rows
        if not k:
            return
        m = self.master
        block = self._rows_np[:k]
        if self.block_writer is not None:
            self.block_writer(ctypes.string_at(self._arr["text"], r.text_len).decode("ascii"),
                              block)
        rows = None
        if self.row_writer is not None and self.block_writer is None or self.sampling:
            rows = [self._row(block[i]) for i in range(k)]
        if self.block_writer is None and self.row_writer is not None:
            for t, row in rows:
                self.row_writer(t, row)
        for ob in self.sampling:
            for t, row in rows:
                ob.sample(t, row)
        m.rows += k

    def _row(self, vals):
        lst = vals.tolist()
        t = lst[0]
        row = lst[1:]
        for j in self.int_cols:
            row[j] = int(row[j])
        return t, tuple(row)

    # failures ------------------------------------------------------------------------------
    def _raise(self, interrupt):
        r, m = self.res, self.master
        slots = m._ordered
        code = r.code
        if code == CL_STOP:
            raise m._stop_requested(interrupt, r.t)
        if code == CL_FMI:
            s = slots[r.slot]
            name = {0: "fmi2Set*", 1: "fmi2DoStep", 2: _GET_OF_KIND.get(r.kind),
                    3: "fmi2Get* (recording)", 4: derivatives.GET,
                    5: derivatives.SET}[r.call]
            raise _StepFail(s, name, r.status, r.t)
        if code == CL_NONFINITE:
            s = slots[r.slot]
            raise _NonFinite(s, s.rnames[r.var], r.value, r.t)
        if code == CL_NONFINITE_IN:
            s = slots[r.slot]
            raise _NonFinite(s, s.rinames[r.var], r.value, r.t, what="input")
        if code == CL_NONFINITE_REC:
            j = m._rec_perm_index(r.var)
            raise _NonFinite(slots[r.slot], m.system.signals[j].var.name, r.value, r.t)
        if code == CL_STEP_TIMEOUT:
            raise step_timeout_failure(r.m, r.t, r.took, m.step_timeout)
        raise RuntimeError(f"compiled loop: unexpected result code {code}")

    def _sync(self):
        """Master.time / steps_done as the Python loop leaves them at this point."""
        r, m = self.res, self.master
        t0, h, rec, n = m.t0, m.h, m.record_every, m.n_steps
        code = r.code
        if code == CL_STOP:
            mm = r.m
            m.steps_done = mm
            if mm > 0:
                m.time = t0 + mm * h if (mm % rec == 0 or mm == n) else t0 + (mm - 1) * h
        elif code in (CL_NONFINITE, CL_NONFINITE_IN) or (code == CL_FMI and r.call != 3):
            # inside step r.m
            m.steps_done = r.m
            m.time = t0 + r.m * h
        else:       # a step completed (sampled or not), or the recording after it failed
            md = r.m_done
            m.steps_done = md
            if md > 0:
                m.time = t0 + md * h if (md % rec == 0 or md == n) else t0 + (md - 1) * h

    # the loop ------------------------------------------------------------------------------
    def run(self, interrupt, timeout, wall0):
        m = self.master
        n = m.n_steps
        clock = time.perf_counter
        progress = [ob for ob in m.observers if type(ob).progress is not Observer.progress]
        pstride = max(1, n // 500)
        next_prog = pstride
        run = self.lib.cl_run
        ctx, res = ctypes.byref(self.ctx), ctypes.byref(self.res)
        rows_max = self.rows_max
        mb = 0
        tap = self.tap_ob is not None
        while mb < n:
            if tap and self.ctx.tap_on:
                self.ctx.tap_stop_m = self._tap_stop(mb)
            code = run(ctx, mb, min(n, mb + STEPS_PER_CALL), rows_max, res)
            self._sync()
            self._drain()
            if tap:
                self._tap_after()
            if code != CL_OK:
                self._raise(interrupt)
            mb = self.res.m_done
            if timeout and self.res.rows and clock() - wall0 > timeout:
                raise timeout_failure(timeout, m.time)
            if progress and mb >= next_prog:
                next_prog = (mb // pstride + 1) * pstride
                for ob in progress:
                    ob.progress(mb)
        m.time = m.t0 + n * m.h
        m.beat[HB_STEP] = n
        m.beat[HB_TIME] = m.time


def choice(master) -> str:
    return getattr(master.system.simulation, "master", "auto") or "auto"


def take_over(master, interrupt, timeout, wall0) -> bool:
    """The hook of Master._loop: run the loop in C if chosen and supported (True), else leave it
    to the Python loop (False). Sets ``master.loop_kind`` ("compiled" | "python") and
    ``master.loop_note`` (why not, or None)."""
    want = choice(master)
    master.loop_kind, master.loop_note = "python", None
    if want == "python":
        return False
    why = unsupported(master)
    lib = None
    if why is None:
        try:
            lib = library()
        except Unavailable as exc:
            why = str(exc)
            master.log(f"warning: simulation.master = {want!r}: the compiled loop is not "
                       f"available ({why}); running the Python master")
    elif want == "compiled":
        master.log(f"warning: simulation.master = 'compiled': {why}; running the Python master")
    master.loop_note = why
    if why is not None:
        return False
    loop = CompiledLoop(master, lib)
    master.loop_kind = "compiled"
    loop.run(interrupt, timeout, wall0)
    return True
