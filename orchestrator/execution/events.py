"""Execution: the scenario-event manipulator (libcosim's ``cosim::scenario_manager``, a
*manipulator*: it writes inputs at the start of a macro step; observers only read).

The master calls :meth:`EventManipulator.fire` at the start of macro step m when m is the step
of the next checked :class:`~pppauv_cosim.setup.events.Event` (the first step whose time
``start + m*h >= event.time``). ``fire`` puts the event's action on its target and gives the
target's slot a hook (``Slot.manip``); :func:`pppauv_cosim.execution.algorithms._set_inputs`
calls the hook right before the slot's inputs go to the FMU -- after Gauss-Seidel/Jacobi copied
the connections into the input buffers, so an action on a connected input acts on what the
connection delivers at that step:

* ``override v``: the input is v (the connection is ignored until a reset);
* ``bias b`` / ``scale k``: the input is ``x + b`` / ``k * x``, x the connection's value (or the
  start value of an unconnected input or tunable parameter), at every step;
* ``ramp v over d``: linear from the value the target had when the event applied (v0 at t_e) to v
  at t_e + d, then v (an override);
* ``reset``: no action; the connection's value (or the start value) again.

A new event on a variable replaces its previous action (actions do not stack). Targets that are
not fed by a connection (unconnected inputs, tunable parameters) are set with fmi2Set* only
when their value changes. A slot whose targets are all reset loses its hook (no cost after).

Every applied event is a record (time, target, action, value, value before, value after): the
value the FMU would have got at that step without the event and the one it gets.

May import: execution.slots.
"""
from __future__ import annotations

from .slots import _KIND_OF, _NonFinite, _StepFail

#: the file in the run folder
EVENTS_CSV = "events.csv"
#: columns of events.csv
COLUMNS = ("time", "target", "action", "value", "value_before", "value_after", "event_time",
           "connection")


class _Target:
    """One manipulated variable of one slot."""

    __slots__ = ("slot", "name", "kind", "buf", "idx", "base", "mode", "last", "vr_arr",
                 "val_arr", "pending")

    def __init__(self, slot, var, start_value):
        from fmpy.fmi2 import fmi2ValueReference

        self.slot = slot
        self.name = var.name
        self.kind = _KIND_OF[var.type]
        vrs = slot._in[self.kind]
        if var.vr in vrs:           # a connected input: its position in the input buffer
            self.buf = slot.in_bufs[self.kind]
            self.idx = vrs.index(var.vr)
        else:                       # unconnected input or tunable parameter: set directly
            self.buf = None
            self.idx = -1
            self.vr_arr = (fmi2ValueReference * 1)(var.vr)
            self.val_arr = (slot.ctypes_of[self.kind] * 1)()
        self.base = start_value     # value of an unconnected target without an action
        self.mode = None            # (action, value[, t_e, v0, duration])
        self.last = start_value     # last value sent to the FMU (unconnected targets)
        self.pending = []           # events fired, recorded at their first application


class EventManipulator:
    """Applies the checked events of a system to a running :class:`~.master.Master`."""

    def __init__(self, events):
        self.events = list(events)
        self.records: list = []       # dicts, COLUMNS
        self._i = 0
        self._targets: dict = {}      # "inst.var" -> _Target
        self._by_slot: dict = {}      # slot -> [_Target]
        self.master = None

    def bind(self, master) -> int:
        """Called once before the loop (after instantiation); returns the step of the first
        event (-1: none)."""
        self.master = master
        for ev in self.events:
            if ev.target in self._targets:
                continue
            s = master.slots[ev.instance]
            tg = _Target(s, ev.var, master.system.instances[ev.instance].value(ev.var.name))
            self._targets[ev.target] = tg
            self._by_slot.setdefault(s, []).append(tg)
        return self._next_step()

    def _next_step(self) -> int:
        return self.events[self._i].step if self._i < len(self.events) else -1

    def fire(self, m: int, t: float) -> int:
        """Put the actions of every event of macro step m on their targets (start of the step);
        returns the step of the next event (-1: none)."""
        evs = self.events
        while self._i < len(evs) and evs[self._i].step <= m:
            ev = evs[self._i]
            self._i += 1
            tg = self._targets[ev.target]
            prev = tg.mode
            if ev.action == "reset":
                tg.mode = None
            elif ev.action == "ramp":
                tg.mode = ("ramp", ev.value, t, None, ev.duration)
            else:
                tg.mode = (ev.action, ev.value)
            tg.pending.append((ev, prev, t))
            tg.slot.manip = self._hook
        return self._next_step()

    # the hook: called by algorithms._set_inputs(s, t) before s's inputs go to the FMU
    def _hook(self, s, t):
        live = False
        for tg in self._by_slot[s]:
            buf = tg.buf
            if buf is not None:
                x = buf[tg.idx]
            else:
                x = tg.base
            if tg.pending:
                self._record(tg, x, t)
            mode = tg.mode
            if mode is None:
                y = x
            else:
                live = True
                y = _value(mode, x, t)
            if buf is not None:
                if mode is not None:
                    buf[tg.idx] = y
            elif y != tg.last and y is not None:
                if tg.kind == "R" and y - y != 0.0:      # inf or nan: never set
                    raise _NonFinite(s, tg.name, y, t, what="input")
                tg.val_arr[0] = y
                fn = s.set_fns[tg.kind]
                st = fn(s.comp, tg.vr_arr, 1, tg.val_arr)
                if st > 1:
                    raise _StepFail(s, f"fmi2Set* (event on {tg.name})", st, t)
                tg.last = y
        if not live:
            s.manip = None            # every target reset: no hook any more

    def _record(self, tg, x, t):
        """Records of the events fired on tg, at their first application (x: the value the
        target gets without any action at this step)."""
        for ev, prev, t_fire in tg.pending:
            before = x if prev is None else _value(prev, x, t)
            mode = tg.mode
            if mode is not None and mode[0] == "ramp" and mode[3] is None:
                tg.mode = mode = ("ramp", mode[1], mode[2], before, mode[4])   # ramp from here
            after = x if mode is None else _value(mode, x, t)
            self.records.append({
                "time": t, "target": ev.target, "action": ev.action,
                "value": "" if ev.value is None else ev.value,
                "value_before": before, "value_after": after, "event_time": ev.time,
                "connection": ev.via or ""})
        tg.pending = []


def _value(mode, x, t):
    """The target's value under ``mode`` at t, x the value without an action."""
    a = mode[0]
    if a == "override":
        return mode[1]
    if a == "bias":
        return x + mode[1]
    if a == "scale":
        return x * mode[1]
    _, v1, t_e, v0, d = mode          # ramp
    v0 = x if v0 is None else v0
    f = (t - t_e) / d
    return v1 if f >= 1.0 else v0 + (v1 - v0) * max(0.0, f)


def write_events_csv(path, records) -> None:
    """events.csv (COLUMNS) written atomically (temporary file + os.replace)."""
    import csv
    import io
    import os

    sio = io.StringIO()
    w = csv.writer(sio, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in records:
        w.writerow([_fmt(r[c]) for c in COLUMNS])
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(sio.getvalue())
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _fmt(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def read_events_csv(path) -> list:
    """events.csv -> [dict] with float time/value columns (for plots and tests)."""
    import csv

    out = []
    with open(path, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            for k in ("time", "value", "value_before", "value_after", "event_time"):
                try:
                    row[k] = float(row[k])
                except (TypeError, ValueError, KeyError):
                    pass
            out.append(row)
    return out
