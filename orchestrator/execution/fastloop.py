"""Optional faster master algorithms: the macro step compiled into straight-line Python (issue 5).

:class:`CompiledGaussSeidel` and :class:`CompiledJacobi` make exactly the FMI calls of
:class:`pppauv_cosim.execution.master.GaussSeidel` / :class:`~pppauv_cosim.execution.master.Jacobi`, in the same
order, on the same buffers, with the same failure exceptions and heartbeat updates. What they
save is the interpreter's work around the calls: when the loop starts (``bind``) they generate
the source of one function for the whole macro step of this system -- every slot's link copies,
``fmi2SetReal``/``fmi2DoStep``/``fmi2GetReal`` calls and finite checks written out with the
function pointers, components, value-reference arrays and buffers bound as module globals of
the generated code -- so no per-step loops over slots and links, no tuple unpacking, no
attribute lookups remain; and the FMI functions are called through function pointers without
``argtypes`` with every argument a ctypes object built once (fmpy's ``argtypes`` conversion
costs about 0.4 us per get/set call, measured: 0.72 -> 0.31 us for a C no-op).

Only for single-rate systems (every ``rate = 1``) and the master's data layout of today (slot
attributes ``sn_plain``, ``ft_plain``, ``all_plain``, ``ins``, ``outs``, ``do_step``, ``rbuf``,
...); otherwise ``bind`` falls back to the generic algorithm, so using them is always safe.

Hook (not done here; orchestrator/master.py belongs to the master's owner)::

    from pppauv_cosim.execution import fastloop
    Master(system, ..., algorithm=fastloop.compiled(system.simulation.algorithm))
    # or once, globally:  master.ALGORITHMS.update(fastloop.ALGORITHMS)

``python -m benchmarks.run`` measures both (table "compiled master").
"""
from __future__ import annotations

import ctypes

from . import algorithms as _alg, heartbeat as _hb, slots as _slots

_RAW = ctypes.CFUNCTYPE(ctypes.c_int)   # a prototype without argtypes: no per-call conversion


def _raw(fn):
    """``fn`` (an fmpy ctypes function with argtypes) as a function pointer without argtypes,
    or None if ``fn`` is not a ctypes function (e.g. a Python wrapper of one)."""
    if not isinstance(fn, ctypes._CFuncPtr) or not getattr(fn, "argtypes", None):
        return None
    return _RAW(ctypes.cast(fn, ctypes.c_void_p).value)

__all__ = ["CompiledGaussSeidel", "CompiledJacobi", "ALGORITHMS", "compiled"]

_NEEDED = ("sn_plain", "sn_scaled", "ft_plain", "ft_scaled", "all_plain", "all_scaled", "ins",
           "outs", "do_step", "rbuf", "rnames", "comp", "h", "rate", "index")


class _Compiled(_alg.Algorithm):
    generic = None            # the master's algorithm class this one reproduces

    def bind(self, master):
        super().bind(master)
        self._fallback = None
        slots = list(master._ordered)
        from . import derivatives

        # input derivatives (execution.derivatives) wrap do_step: use the generic algorithm
        ok = all(s.rate == 1 for s in slots) and all(
            all(hasattr(s, a) for a in _NEEDED) for s in slots) and \
            getattr(master, "events", None) is None and \
            not derivatives.active(master)      # scenario events, input derivatives: the generic loop
        if not ok:
            self._fallback = self.generic()
            self._fallback.bind(master)
            self._step = self._fallback.step
            self.source = None
            return
        src, ns = self._generate(master, slots)
        self.source = src
        exec(compile(src, f"<{self.name} compiled for {len(slots)} instances>", "exec"), ns)
        self._step = ns["step"]

    def step(self, m, t):
        # the master may fetch ``algorithm.step`` before ``bind``: dispatch here
        return self._step(m, t)

    # code generation helpers ------------------------------------------------------------------
    @staticmethod
    def _names(ns, prefix, obj):
        key = f"{prefix}{len(ns)}"
        ns[key] = obj
        return key

    def _copies(self, ns, links, scaled, out, indent):
        for dbuf, c, d, sbuf, a, b in links:
            out.append(f"{indent}{self._names(ns, 'd', dbuf)}[{c}:{d}] = "
                       f"{self._names(ns, 's', sbuf)}[{a}:{b}]")
        for dbuf, c, d, sbuf, a, b, g, o in scaled:
            gk, ok = self._names(ns, "g", list(g)), self._names(ns, "o", list(o))
            out.append(f"{indent}{self._names(ns, 'd', dbuf)}[{c}:{d}] = [x * gi + oi for x, gi, oi "
                       f"in zip({self._names(ns, 's', sbuf)}[{a}:{b}], {gk}, {ok})]")

    def _beat(self, ns, s, out, indent, have_beat):
        if have_beat:
            out.append(f"{indent}beat[{_hb.HB_INST}] = {s.index}")

    def _call(self, ns, fn, s, vr, nv, buf):
        """Source of one get/set call: through a raw function pointer with ctypes arguments
        built once (saves fmpy's per-call argtypes conversion), else the callable as given."""
        raw = _raw(fn)
        v, b = self._names(ns, "v", vr), self._names(ns, "b", buf)
        if raw is None:
            return f"{self._names(ns, 'f', fn)}({self._names(ns, 'c', s.comp)}, {v}, {nv}, {b})"
        c = self._names(ns, "p", ctypes.c_void_p(s.comp))
        n = self._names(ns, "n", ctypes.c_size_t(nv))
        return f"{self._names(ns, 'f', raw)}({c}, {v}, {n}, {b})"

    def _sets(self, ns, s, sk, ck, out, indent):
        if s.ribuf is not None:
            rb = self._names(ns, "b", s.ribuf)
            out.append(f"{indent}x = sum({rb}[:])")
            out.append(f"{indent}if x - x != 0.0:")
            out.append(f"{indent}    nonfinite_in({sk}, t)")
        for fn, vr, nv, buf in s.ins:
            out.append(f"{indent}st = {self._call(ns, fn, s, vr, nv, buf)}")
            out.append(f"{indent}if st:")
            out.append(f"{indent}    StepFail({sk}, 'fmi2Set*', st, t)")

    def _dostep(self, ns, s, sk, ck, out, indent):
        raw = _raw(s.do_step)
        if raw is None:
            out.append(f"{indent}st = {self._names(ns, 'f', s.do_step)}({ck}, t, {s.h!r}, 1)")
        else:
            c = self._names(ns, "p", ctypes.c_void_p(s.comp))
            hh = self._names(ns, "h", ctypes.c_double(s.h))
            out.append(f"{indent}st = {self._names(ns, 'f', raw)}({c}, c_double(t), {hh}, "
                       "fmi2True)")
        out.append(f"{indent}if st:")
        out.append(f"{indent}    StepFail({sk}, 'fmi2DoStep', st, t)")

    def _gets(self, ns, s, sk, ck, out, indent):
        for fn, vr, nv, buf, k in s.outs:
            out.append(f"{indent}st = {self._call(ns, fn, s, vr, nv, buf)}")
            out.append(f"{indent}if st:")
            out.append(f"{indent}    StepFail({sk}, {_alg.GET_NAMES[k]!r}, st, t + {s.h!r})")
        if s.rbuf is not None:
            rk = self._names(ns, "r", s.rbuf)
            out.append(f"{indent}x = sum({rk}[:])")
            out.append(f"{indent}if x - x != 0.0:")
            out.append(f"{indent}    nonfinite({sk}, {rk}, t + {s.h!r})")

    def _namespace(self, master):
        have_beat = getattr(master, "beat", None) is not None and hasattr(_hb, "HB_INST")
        ns = {"StepFail": _slots.check_status, "nonfinite": _alg.raise_nonfinite,
              "nonfinite_in": _alg.raise_nonfinite_input, "__builtins__": __builtins__,
              "c_double": ctypes.c_double, "fmi2True": ctypes.c_int(1)}
        if have_beat:
            ns["beat"] = master.beat
        return ns, have_beat


class CompiledGaussSeidel(_Compiled):
    """:class:`pppauv_cosim.execution.master.GaussSeidel`, compiled per system (see the module doc)."""

    name = "gauss-seidel"
    generic = _alg.GaussSeidel

    def _generate(self, master, slots):
        ns, have_beat = self._namespace(master)
        out = ["def step(m, t):"]
        ind = "    "
        for s in slots:
            self._copies(ns, s.sn_plain, s.sn_scaled, out, ind)
        for s in slots:
            sk, ck = self._names(ns, "S", s), self._names(ns, "c", s.comp)
            self._copies(ns, s.ft_plain, s.ft_scaled, out, ind)
            self._beat(ns, s, out, ind, have_beat)
            self._sets(ns, s, sk, ck, out, ind)
            self._dostep(ns, s, sk, ck, out, ind)
            self._gets(ns, s, sk, ck, out, ind)
        out.append(ind + "return None")
        return "\n".join(out) + "\n", ns


class CompiledJacobi(_Compiled):
    """:class:`pppauv_cosim.execution.master.Jacobi`, compiled per system (see the module doc)."""

    name = "jacobi"
    generic = _alg.Jacobi

    def _generate(self, master, slots):
        ns, have_beat = self._namespace(master)
        out = ["def step(m, t):"]
        ind = "    "
        keys = [(self._names(ns, "S", s), self._names(ns, "c", s.comp)) for s in slots]
        for s, (sk, ck) in zip(slots, keys):
            self._beat(ns, s, out, ind, have_beat)
            self._copies(ns, s.all_plain, s.all_scaled, out, ind)
            self._sets(ns, s, sk, ck, out, ind)
        for s, (sk, ck) in zip(slots, keys):
            self._beat(ns, s, out, ind, have_beat)
            self._dostep(ns, s, sk, ck, out, ind)
        for s, (sk, ck) in zip(slots, keys):
            self._beat(ns, s, out, ind, have_beat)
            self._gets(ns, s, sk, ck, out, ind)
        out.append(ind + "return None")
        return "\n".join(out) + "\n", ns


ALGORITHMS = {"gauss-seidel": CompiledGaussSeidel, "jacobi": CompiledJacobi}


def compiled(name: str) -> _alg.Algorithm:
    """A compiled algorithm instance for ``simulation.algorithm`` = ``name``."""
    return ALGORITHMS[name]()
