"""Setup phase: scenario events (``[[events]]``), parsed with the scenario and checked against the
FMUs' modelDescriptions -- what OSP libcosim calls a scenario (``cosim::scenario``: timed
variable actions applied by a manipulator at the start of a macro step).

Schema (one table per event, listed in time order)::

    [[events]]
    time = 300.0                        # [s], start <= time <= stop; applied at the first macro
                                        # step whose start time is >= time
    target = "leader.current_speed"     # instance.variable: an input or a tunable parameter
    action = "override"                 # override | bias | scale | ramp | reset
    value = 0.8                         # override: the new value; bias: added; scale: factor;
                                        # ramp: final value (linear from the value at `time`)
    duration = 20.0                     # ramp only [s]

* ``override`` replaces the input (a connected input ignores its connection until a ``reset``);
  ``bias`` adds to and ``scale`` multiplies what the input would get otherwise (the connection's
  value, or the start value of an unconnected input or parameter); ``ramp`` goes linearly from
  the value the target has when the event applies to ``value`` in ``duration`` seconds and then
  holds it (an override); ``reset`` removes the action, the input gets its connection's value
  or its start value again. libcosim's vocabulary: override, bias, reset; scale and ramp are ours.
* In a ``[formation]`` the vehicle's plant instance has the vehicle's name, so ``f1.tau_X`` is
  follower 1's surge force as its plant receives it (the ``f1_ctrl.tau_X -> f1.tau_X``
  connection); ``action = "scale"`` there is an actuator fault (``value = 0.5``: half the
  commanded thrust reaches the plant). A vehicle name with a variable its plant does not have
  resolves to the one block of the vehicle that has it as an input or tunable parameter
  (``f1.k_1`` -> ``f1_ctrl.k_1`` if only the controller has ``k_1``).
* A glob over instance names acts on every instance that has the variable:
  ``target = "*.current_speed"`` changes the current of every plant at once.

:func:`parse_events` (scenario level: types, keys, times, order) and :func:`resolve_events`
(system level: target, causality, variability, values, conflicts) raise one-line
:class:`~pppauv_cosim.errors.ScenarioError`\\ s. May import: errors.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import did_you_mean

ACTIONS = ("override", "bias", "scale", "ramp", "reset")
KEYS = ("time", "target", "action", "value", "duration")
#: actions that only make sense on Real variables
REAL_ONLY = ("bias", "scale", "ramp")


@dataclass
class EventSpec:
    """One ``[[events]]`` table as written (scenario level; no FMU opened)."""

    index: int
    time: float               # [s]
    target: str               # "instance.variable" as written
    action: str
    value: object = None      # None for reset
    duration: float = 0.0     # [s], ramp only
    key: str = ""             # "events[i]"

    def as_dict(self) -> dict:
        return event_table(self)


def event_table(ev) -> dict:
    """An ``[[events]]`` table of ``ev`` (an EventSpec as written, or a checked Event with its
    target resolved): time, target, action, value (not for reset), duration (ramp only)."""
    d = {"time": ev.time, "target": ev.target, "action": ev.action}
    if ev.value is not None:
        d["value"] = ev.value
    if ev.action == "ramp":
        d["duration"] = ev.duration
    return d


@dataclass
class Event:
    """A checked event (system level): the variable it acts on and the macro step it applies at."""

    index: int
    time: float               # [s] as written
    step: int                 # macro step m at whose start it applies (t = start + m*h >= time)
    instance: str
    var: object               # setup.system.Variable
    action: str
    value: object
    duration: float
    key: str
    target: str               # "instance.variable" (resolved)
    written: str              # target as written (a vehicle name may have been resolved)
    via: str | None = None    # "src.out -> dst.in" when the target is a connected input

    def as_dict(self) -> dict:
        d = {"time": self.time, "step": self.step, "target": self.target, "action": self.action,
             "value": self.value, "duration": self.duration, "connection": self.via}
        if self.written != self.target:
            d["written"] = self.written
        return d


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def parse_events(ctx, raw, simulation) -> list:
    """``[[events]]`` -> [EventSpec]: every key known and typed, ``start <= time <= stop``,
    listed in time order, ``value`` given except for ``reset``, ``duration > 0`` for ``ramp``
    only. ``ctx.err(key, message, hint)`` builds the error."""
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise ctx.err("events", "expected an array of tables",
                      "write each event as an [[events]] table")
    out = []
    for i, t in enumerate(raw):
        key = f"events[{i}]"
        if not isinstance(t, dict):
            raise ctx.err(key, "expected a table", "write each event as an [[events]] table")
        for k in t:
            if k not in KEYS:
                raise ctx.err(f"{key}.{k}", "unknown key",
                              did_you_mean(k, KEYS) or ("known keys: " + ", ".join(KEYS)))
        for k in ("time", "target", "action"):
            if k not in t:
                raise ctx.err(key, f"missing key '{k}'",
                              {"time": "add time = <seconds>",
                               "target": 'add target = "instance.variable"',
                               "action": "add action = \"override\" (or " +
                                         ", ".join(ACTIONS[1:]) + ")"}[k])
        tm = t["time"]
        if not _is_number(tm) or not math.isfinite(float(tm)):
            raise ctx.err(f"{key}.time", f"expected a finite number of seconds, got {tm!r}",
                          "write e.g. time = 300.0")
        tm = float(tm)
        if tm < simulation.start or tm > simulation.stop:
            raise ctx.err(f"{key}.time", f"{tm} is outside the run [{simulation.start}, "
                          f"{simulation.stop}]", "give a time between simulation.start and stop")
        target = t["target"]
        if not isinstance(target, str):
            raise ctx.err(f"{key}.target", f"expected a string, got {target!r}",
                          'write e.g. target = "leader.current_speed"')
        inst, dot, var = target.partition(".")
        if not dot or not inst or not var:
            raise ctx.err(f"{key}.target", f"'{target}' is not of the form 'instance.variable'",
                          'write e.g. target = "leader.current_speed"')
        action = t["action"]
        if action not in ACTIONS:
            raise ctx.err(f"{key}.action", f"{action!r} is not one of " +
                          ", ".join(f"'{a}'" for a in ACTIONS),
                          did_you_mean(str(action), ACTIONS) or "pick one of them")
        value = t.get("value")
        if action == "reset":
            if value is not None:
                raise ctx.err(f"{key}.value", "a reset takes no value (it goes back to the "
                              "connection or the start value)", "remove value")
        else:
            if value is None:
                raise ctx.err(key, f"missing key 'value' ({action} needs one)",
                              {"override": "add value = <new value>",
                               "bias": "add value = <offset added to the input>",
                               "scale": "add value = <factor, e.g. 0.5>",
                               "ramp": "add value = <final value>"}[action])
            if isinstance(value, float) and not math.isfinite(value):
                raise ctx.err(f"{key}.value", f"must be finite, got {value}")
            if not isinstance(value, (bool, int, float)):
                raise ctx.err(f"{key}.value", f"expected a number or a boolean, got {value!r}",
                              "write e.g. value = 0.8")
            if action in REAL_ONLY and not _is_number(value):
                raise ctx.err(f"{key}.value", f"{action} needs a number, got {value!r}",
                              "write e.g. value = 0.5")
        dur = t.get("duration")
        if action == "ramp":
            if dur is None:
                raise ctx.err(key, "missing key 'duration' (a ramp needs one)",
                              "add duration = <seconds>")
            if not _is_number(dur) or not math.isfinite(float(dur)) or dur <= 0:
                raise ctx.err(f"{key}.duration", f"must be a number > 0 s, got {dur!r}",
                              "write e.g. duration = 20.0")
            dur = float(dur)
        elif dur is not None:
            raise ctx.err(f"{key}.duration", f"only a ramp has a duration (action = '{action}')",
                          "remove duration or use action = \"ramp\"")
        if out and tm < out[-1].time:
            raise ctx.err(f"{key}.time", f"{tm} is before events[{i - 1}].time = {out[-1].time}",
                          "list the events in time order")
        out.append(EventSpec(index=i, time=tm, target=target, action=action,
                             value=value, duration=dur or 0.0, key=key))
    return out


# ----------------------------------------------------------------------------------------------
# system level

_CHANGEABLE = "an input or a tunable parameter"


def _changeable(var) -> bool:
    return var.causality == "input" or (var.causality == "parameter"
                                        and var.variability == "tunable")


def _expand_target(scenario, spec, instances, connections, vehicles):
    """[(Instance, Variable)]: one, or for a glob over instance names (``"*.current_speed"``)
    every instance whose FMU has that input or tunable parameter (declaration order)."""
    import fnmatch

    inst_pat, _, var_name = spec.target.partition(".")
    if not any(ch in inst_pat for ch in "*?["):
        return [_resolve_target(scenario, spec, instances, connections, vehicles)]
    found = [(i, i.fmu.variables[var_name]) for n, i in instances.items()
             if fnmatch.fnmatchcase(n, inst_pat) and var_name in i.fmu.variables
             and _changeable(i.fmu.variables[var_name])]
    if not found:
        cands = sorted({v.name for n, i in instances.items() if fnmatch.fnmatchcase(n, inst_pat)
                        for v in i.fmu.variables.values() if _changeable(v)})
        raise scenario.error(f"{spec.key}.target", f"'{spec.target}' matches no input or "
                             "tunable parameter of an instance",
                             did_you_mean(var_name, cands) or
                             ("the pattern matches no instance" if not cands else
                              "their inputs and tunable parameters: " + ", ".join(cands[:12])))
    return found


def _resolve_target(scenario, spec, instances, connections, vehicles):
    """(Instance, Variable) of spec.target; a vehicle name falls back to the vehicle's blocks."""
    key = f"{spec.key}.target"
    inst_name, _, var_name = spec.target.partition(".")
    inst = instances.get(inst_name)
    veh = {v.name: v for v in vehicles}.get(inst_name)
    if inst is None and veh is None:
        names = list(instances) + [v.name for v in vehicles if v.name not in instances]
        raise scenario.error(key, f"'{inst_name}' is not an instance or a vehicle",
                             did_you_mean(inst_name, names) or ("instances: " + ", ".join(names)))
    if inst is not None and var_name in inst.fmu.variables:
        return inst, inst.fmu.variables[var_name]
    if veh is not None:   # vehicle name: the one block of the vehicle with this settable variable
        blocks = [instances[n] for n in (veh.plant, veh.controller, veh.reference,
                                         veh.disturbance) if n is not None and n in instances]
        found = [b for b in blocks if var_name in b.fmu.variables
                 and _changeable(b.fmu.variables[var_name])]
        if len(found) == 1:
            return found[0], found[0].fmu.variables[var_name]
        if len(found) > 1:
            raise scenario.error(key, f"vehicle '{veh.name}': '{var_name}' is a variable of "
                                 + " and ".join(f"'{b.name}'" for b in found),
                                 "name the instance: " + " or ".join(
                                     f'"{b.name}.{var_name}"' for b in found))
        cands = sorted({v.name for b in blocks for v in b.fmu.variables.values()
                        if _changeable(v)})
        raise scenario.error(key, f"vehicle '{veh.name}' has no input or tunable parameter "
                             f"'{var_name}'", did_you_mean(var_name, cands) or
                             did_you_mean(var_name, cands, cutoff=0.5) or
                             "see the blocks' variables with `fmpy info`")
    cands = [v.name for v in inst.fmu.variables.values() if _changeable(v)]
    raise scenario.error(key, f"'{spec.target}' is not a variable of {inst.model_name}",
                         did_you_mean(var_name, cands) or did_you_mean(var_name, cands, 0.5) or
                         did_you_mean(var_name, list(inst.fmu.variables)) or
                         ("its inputs and tunable parameters: " + ", ".join(cands[:12])
                          if cands else f"{inst.model_name} has no input or tunable parameter"))


def resolve_events(scenario, instances: dict, connections: list, vehicles: list,
                   warnings: list) -> list:
    """Check ``scenario.events`` against the FMUs; returns [Event] in time order.

    Checks: the target exists (did-you-mean) and is an input or a tunable parameter (a fixed
    parameter cannot change during the run; an output names the input it feeds); bias, scale
    and ramp act on Real variables; an override's value fits the variable's type and
    min/max; no two events act on one variable at the same macro step, none but a reset
    during a ramp, a reset follows an action on the same variable. An event after the last
    macro step (time > start + (n-1)*h) has no effect: a warning."""
    specs = getattr(scenario, "events", None) or []
    sim = scenario.simulation
    h, t0, n = sim.step, sim.start, sim.n_steps
    out: list = []
    feeds = {(c.dst, c.dst_var.name): c for c in connections}
    state: dict = {}   # target -> (last event, ramp end time or None, active)
    resolved = []
    for spec in specs:
        for inst, var in _expand_target(scenario, spec, instances, connections, vehicles):
            resolved.append((spec, inst, var))
    for spec, inst, var in resolved:
        target = f"{inst.name}.{var.name}"
        key = spec.key
        if not _changeable(var):
            if var.causality == "parameter":
                what = "a fixed parameter" if var.variability == "fixed" else \
                    f"a {var.variability} parameter"
                raise scenario.error(f"{key}.target", f"'{target}' is {what} of "
                                     f"{inst.model_name}: it cannot change during the run",
                                     f"set it for the whole run under [instances.{inst.name}."
                                     "parameters] (or --set); events change inputs and tunable "
                                     "parameters")
            if var.causality == "output":
                fed = [c for c in connections if c.src == inst.name and c.src_var.name == var.name]
                hint = (f"events change inputs: write target = \"{fed[0].dst_ref}\" (the input "
                        "this output feeds)" if fed else "events change inputs and tunable "
                        "parameters")
            else:
                hint = "events change inputs and tunable parameters"
            raise scenario.error(f"{key}.target", f"'{target}' is {_article(var.causality)} of "
                                 f"{inst.model_name}, not {_CHANGEABLE}", hint)
        if var.type == "String":
            raise scenario.error(f"{key}.target", f"'{target}' is a String; events act on Real, "
                                 "Integer and Boolean variables")
        if spec.action in REAL_ONLY and var.type != "Real":
            raise scenario.error(f"{key}.action", f"{spec.action} needs a Real variable; "
                                 f"'{target}' is {var.type}", "use override or reset")
        value = spec.value
        if spec.action in ("override", "ramp"):
            value = _coerce_value(scenario, f"{key}.value", var, value)
        elif value is not None:
            value = float(value)
        step = max(0, math.ceil((spec.time - t0) / h - 1e-9))
        if step >= n:
            warnings.append(f"{scenario.file}: {key}.time: {spec.time} is after the last macro "
                            f"step (t = {t0 + (n - 1) * h!r}); the event has no effect")
        prev = state.get(target)
        if prev is not None:
            p, ramp_end, active = prev
            if p.step == step:
                raise scenario.error(f"{key}.time", f"events[{p.index}] and events[{spec.index}] "
                                     f"both act on '{target}' at t = {t0 + step * h:g} s (the "
                                     "same macro step)", "keep one of them or move one to a later "
                                     "time")
            if ramp_end is not None and spec.time < ramp_end - 1e-9 * h and spec.action != "reset":
                raise scenario.error(f"{key}.time", f"'{target}' is still ramping (events"
                                     f"[{p.index}] ends at {ramp_end:g} s) at {spec.time:g} s",
                                     "start this event after the ramp or reset first")
        if spec.action == "reset" and (prev is None or not prev[2]):
            raise scenario.error(f"{key}.action", f"reset of '{target}' at {spec.time:g} s: no "
                                 "earlier event acts on it", "remove the reset or add the event "
                                 "it ends")
        via = feeds.get((inst.name, var.name))
        ev = Event(index=spec.index, time=spec.time, step=step, instance=inst.name, var=var,
                   action=spec.action, value=value, duration=spec.duration, key=key,
                   target=target, written=spec.target,
                   via=f"{via.src_ref} -> {via.dst_ref}" if via is not None else None)
        state[target] = (ev, spec.time + spec.duration if spec.action == "ramp" else None,
                         spec.action != "reset")
        out.append(ev)
    return out


def _article(word: str) -> str:
    return ("an " if word[:1] in "aeiou" else "a ") + word


def _coerce_value(scenario, key, var, value):
    t = var.type
    if t == "Real":
        if not _is_number(value):
            raise scenario.error(key, f"'{var.name}' is Real; got {value!r}",
                                 "write a number, e.g. value = 0.5")
        value = float(value)
    elif t in ("Integer", "Enumeration"):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int) or isinstance(value, bool):
            raise scenario.error(key, f"'{var.name}' is {t}; got {value!r}",
                                 "write an integer")
    elif t == "Boolean":
        if not isinstance(value, bool):
            raise scenario.error(key, f"'{var.name}' is Boolean; got {value!r}",
                                 "write true or false")
    if t != "Boolean":
        lo, hi = var.min, var.max
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise scenario.error(key, f"{value!r} is outside the range of '{var.name}' "
                                 f"[{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]",
                                 "give a value within the modelDescription's min/max")
    return value
