"""Execution: the master algorithms (one interface, :class:`Algorithm`; :class:`GaussSeidel`,
:class:`Jacobi`), as libcosim's ``algorithm/`` -- see docs/ARCHITECTURE.md for the timing.

May import: execution.slots, execution.heartbeat."""
from __future__ import annotations

import math

from .heartbeat import HB_INST
from .slots import _NonFinite, check_status

# ----------------------------------------------------------------------------------------------
# algorithms


class Algorithm:
    """Master algorithm interface: advance every (active) instance from t to t+h.

    ``bind(master)`` is called once before the loop; ``step(m, t)`` per macro step m (t = start
    + m*h). Implementations raise the master's internal failure exceptions; the master turns
    them into :class:`~pppauv_cosim.errors.RunFailure`.
    """

    name = "abstract"

    def bind(self, master) -> None:   # master: execution.master.Master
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
    """Set s's input buffers on the FMU; t (or None) names the time of a failure. A slot with
    scenario events first lets their manipulator rewrite the buffers (execution.events)."""
    if s.manip is not None:
        s.manip(s, t)
    rb = s.ribuf
    if rb is not None:
        x = sum(rb[:])
        if x - x != 0.0:
            raise_nonfinite_input(s, t)
    comp = s.comp
    for fn, vr, n, buf in s.ins:
        st = fn(comp, vr, n, buf)
        if st:
            check_status(s, "fmi2Set*", st, t)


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
        if st:
            check_status(s, GET_NAMES[k], st, t)
    rb = s.rbuf
    if rb is not None:
        x = sum(rb[:])
        if x - x != 0.0:
            raise_nonfinite(s, rb, t)


def raise_nonfinite_input(s, t):
    """Name the first non-finite Real input of ``s`` about to be set at ``t``."""
    for i, v in enumerate(s.ribuf):
        if not math.isfinite(v):
            raise _NonFinite(s, s.rinames[i], v, t, what="input")


def raise_nonfinite(s, rb, t):
    """Name the first non-finite value of ``rb`` (the slot's read buffer): :class:`_NonFinite`."""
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
            if st:
                check_status(s, "fmi2DoStep", st, t)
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
            if st:
                check_status(s, "fmi2DoStep", st, t)
        for s in active:
            hs = s.h if m + s.rate <= n else (n - m) * h
            beat[HB_INST] = s.index
            _read_outputs(s, t + hs)


ALGORITHMS = {"gauss-seidel": GaussSeidel, "jacobi": Jacobi}


