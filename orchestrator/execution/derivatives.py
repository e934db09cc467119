"""Execution: first-order FMI input derivatives on the connections that allow them (issue 12
item 2, SPEC §12.1).

On a connection whose source declares ``maxOutputDerivativeOrder ≥ 1`` and whose target
``canInterpolateInputs`` (both from the modelDescription, read at setup:
:func:`pppauv_cosim.setup.system.derivative_connections`), the master reads
``fmi2GetRealOutputDerivatives`` (order 1) of the source after the source's step and passes it
with ``fmi2SetRealInputDerivatives`` (order 1) to the target before the target's ``fmi2DoStep``;
the target may then integrate the ramp u(t) = u(t_k) + u̇(t_k)(t − t_k) instead of holding
u(t_k) (a held continuous disturbance leaves the observer a residual h·sup|U̇d|, a ramp
½h·sup|U̇d|, SPEC §12.1). The derivative of ``gain·y + offset`` is ``gain·ẏ``.

When each is read:

* links read at the start of the macro step (Gauss–Seidel snapshot links -- outputs without
  direct feedthrough, cut loop links -- and every link of Jacobi): the source's derivative at t,
  read at the start of the macro step (after the source's previous step), set before any
  instance steps;
* Gauss–Seidel feedthrough links: read right before the target's ``fmi2DoStep``, after the
  source stepped (the value the target gets is the source's output at t + h, and so is the
  derivative).

Scenario key ``simulation.input_derivatives = "auto"`` (default: use them wherever both sides
declare them) or ``"off"``; the links in use are in metadata.json (``input_derivatives``).
The compiled master (execution.fastloop) falls back to the generic algorithm when links are in
use (:func:`active`). The C loop (execution.cloop) makes the same calls itself: it takes the
groups from ``master._derivative_plan`` and the unwrapped step / ``fmi2DoStep`` from
:func:`inner_step` / :func:`inner_do_step`.

May import: execution.slots, execution.heartbeat; fmpy.
"""
from __future__ import annotations

from .heartbeat import HB_INST
from .slots import _StepFail

GET = "fmi2GetRealOutputDerivatives"
SET = "fmi2SetRealInputDerivatives"


def active(master) -> bool:
    """True when the master passes input derivatives on at least one connection."""
    return bool(getattr(master, "_derivative_plan", None))


class _Group:
    """The derivative links from one source slot to one target slot, read at one moment."""

    def __init__(self, src, dst, conns):
        from fmpy.fmi2 import fmi2Integer, fmi2Real, fmi2ValueReference

        n = len(conns)
        self.src, self.dst, self.n = src, dst, n
        self.svr = (fmi2ValueReference * n)(*[c.src_var.vr for c in conns])
        self.dvr = (fmi2ValueReference * n)(*[c.dst_var.vr for c in conns])
        self.order = (fmi2Integer * n)(*([1] * n))
        self.sbuf = (fmi2Real * n)()
        self.dbuf = (fmi2Real * n)()
        self.gains = [float(c.gain) for c in conns]
        self.plain = all(g == 1.0 for g in self.gains)
        self.get = src.fmu._functions[GET] if hasattr(src.fmu, "_functions") else None
        self.set = dst.fmu._functions[SET] if hasattr(dst.fmu, "_functions") else None
        if self.get is None:
            self.get = getattr(src.fmu, GET)
        if self.set is None:
            self.set = getattr(dst.fmu, SET)

    def read(self, t):
        st = self.get(self.src.comp, self.svr, self.n, self.order, self.sbuf)
        if st > 1:
            raise _StepFail(self.src, GET, st, t)
        if self.plain:
            self.dbuf[:] = self.sbuf[:]
        else:
            self.dbuf[:] = [x * g for x, g in zip(self.sbuf, self.gains)]

    def write(self, t):
        st = self.set(self.dst.comp, self.dvr, self.n, self.order, self.dbuf)
        if st > 1:
            raise _StepFail(self.dst, SET, st, t)


def install(master) -> list:
    """Set up the derivative links of ``master.system.derivative_links_used`` on the running
    master (after instantiation): wraps ``master.algorithm.step`` (reads at the start of the
    macro step) and the targets' ``do_step`` (GS feedthrough reads, then every set). Returns the
    groups (empty: nothing changed)."""
    conns = list(getattr(master.system, "derivative_connections", None) or [])
    if not conns:
        master._derivative_plan = []
        return []
    generic = getattr(master.algorithm, "generic", None)       # compiled: the class it mirrors
    jacobi = "jacobi" in (master.algorithm.name, getattr(generic, "name", None))
    by: dict = {}
    for c in conns:
        at_start = jacobi or c.snapshot
        by.setdefault((c.src, c.dst, at_start), []).append(c)
    groups = []
    start_groups = []
    per_target: dict = {}
    for (src, dst, at_start), cs in by.items():
        g = _Group(master.slots[src], master.slots[dst], cs)
        g.at_start = at_start
        groups.append(g)
        if at_start:
            start_groups.append(g)
        per_target.setdefault(dst, []).append(g)
    master._derivative_plan = groups
    beat = master.beat

    # 1. reads at the start of the macro step (derivative at t)
    alg = master.algorithm
    inner = type(alg).step

    def step(m, t, _inner=inner, _alg=alg, _gs=start_groups):
        for g in _gs:
            beat[HB_INST] = g.src.index
            g.read(t)
        return _inner(_alg, m, t)

    step.derivatives_inner = inner
    alg.step = step
    # 2. before each target's doStep: feedthrough reads, then set every derivative input
    for dst, gs in per_target.items():
        s = master.slots[dst]
        orig = s.do_step
        late = [g for g in gs if not g.at_start]

        def do_step(comp, t, h, flag, _orig=orig, _gs=gs, _late=late):
            for g in _late:
                g.read(t)
            for g in _gs:
                g.write(t)
            return _orig(comp, t, h, flag)

        do_step.derivatives_inner = orig
        s.do_step = do_step
    return groups


def inner_step(alg):
    """The unbound step function under this module's wrapper of ``alg.step`` (None: the step
    is not wrapped by :func:`install`, or not only by it)."""
    return getattr(alg.step, "derivatives_inner", None)


def inner_do_step(slot):
    """The slot's ``fmi2DoStep`` under this module's wrapper (itself when not wrapped)."""
    return getattr(slot.do_step, "derivatives_inner", slot.do_step)


def describe(system) -> dict:
    """What metadata.json records: the mode and the connections with derivatives."""
    return {"mode": getattr(system.simulation, "input_derivatives", "auto"),
            "links": [f"{c.src_ref} -> {c.dst_ref}"
                      for c in getattr(system, "derivative_connections", None) or []]}

