"""Scenario events as an OSP scenario file (libcosim / cosim-cli), written beside an exported
``.ssp`` (SSP 1.0 has no place for timed events).

libcosim's format (``src/cosim/scenario_parser.cpp``; the OSP documentation "Scenario"): JSON or
YAML with ``events``, each ``{"time": s, "model": instance, "variable": name, "action":
"override" | "bias" | "reset", "value": v}`` (no value for reset), optional ``defaults`` and
``end`` [s]; unknown keys are ignored. Load it with ``cosim run X.ssp --scenario X.json`` or
libcosimpy ``CosimExecution.load_scenario(CosimManipulator.create_scenario_manager(), path)``.

Our actions map as follows (:func:`osp_events`):

* override, bias, reset: one libcosim event each, as they are;
* scale of an unconnected input or tunable parameter (its value without the action is the start
  value x0, a constant): an override with ``value * x0`` -- exact;
* ramp of an unconnected target: an override at every macro step of the ramp (the value our
  master gives at that step start -- exact), thinned to :data:`MAX_RAMP_EVENTS` per ramp with a
  warning if the ramp is longer;
* scale or ramp of a connected input (the value depends on the connection at each step): not
  expressible with override/bias; left out with a warning. The package's own annotation
  (``org.pppauv-cosim.scenario``) keeps every event, so pppauv-cosim replays the ``.ssp`` in full.

May import: errors; setup.events (types).
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

MAX_RAMP_EVENTS = 1000


def _static_value(mode, x0):
    """Value of an unconnected target under ``mode`` (x0 = start value), or None for a ramp."""
    if mode is None:
        return x0
    a, v = mode
    return {"override": v, "bias": None if x0 is None else x0 + v,
            "scale": None if x0 is None else x0 * v}.get(a)


def osp_events(system) -> tuple[list, list]:
    """(libcosim events, warnings) for ``system.events``."""
    sim = system.simulation
    t0, h = sim.start, sim.step
    out, warns = [], []
    modes: dict = {}          # target -> (action, value) of the last event (unconnected targets)
    left_out: set = set()     # targets whose last event was left out (their reset goes too)
    for ev in system.events:
        inst, var = ev.instance, ev.var.name
        base = {"time": ev.time, "model": inst, "variable": var}
        x0 = system.instances[inst].value(var)
        if ev.action == "reset" and ev.target in left_out:
            left_out.discard(ev.target)
            continue
        left_out.discard(ev.target)
        if ev.action in ("override", "bias", "reset"):
            e = dict(base, action=ev.action)
            if ev.action != "reset":
                e["value"] = ev.value
            out.append(e)
            modes[ev.target] = None if ev.action == "reset" else (ev.action, ev.value)
            continue
        if ev.via is not None:
            warns.append(f"{ev.key}: {ev.action} of the connected input {ev.target} ({ev.via}) "
                         "has no OSP scenario form (libcosim: override, bias, reset); left out of "
                         "the .json (kept in the .ssp's org.pppauv-cosim.scenario annotation)")
            left_out.add(ev.target)
            continue
        if ev.action == "scale":
            if x0 is None:
                warns.append(f"{ev.key}: scale of {ev.target}: no start value to scale; left out")
                continue
            v = x0 * ev.value
            out.append(dict(base, action="override", value=v,
                            pppauv_cosim={"action": "scale", "value": ev.value}))
            modes[ev.target] = ("override", v)
            continue
        # ramp of an unconnected target: overrides at the macro steps of the ramp
        v0 = _static_value(modes.get(ev.target), x0)
        if v0 is None:
            warns.append(f"{ev.key}: ramp of {ev.target}: its value at the start of the ramp is "
                         "not known statically; left out")
            continue
        v1, d = float(ev.value), ev.duration
        t_e = t0 + ev.step * h
        n = max(1, int(round(d / h)))
        stride = max(1, -(-n // MAX_RAMP_EVENTS))
        if stride > 1:
            warns.append(f"{ev.key}: ramp of {ev.target} over {n} steps written as "
                         f"{-(-n // stride)} overrides (every {stride} steps): approximate")
        for k in range(0, n + 1, stride):
            t = t_e + k * h
            f = (t - t_e) / d
            val = v1 if f >= 1.0 else v0 + (v1 - v0) * max(0.0, f)
            out.append(dict(base, time=t, action="override", value=val,
                            **({"pppauv_cosim": {"action": "ramp", "value": v1, "duration": d}}
                               if k == 0 else {})))
        if n % stride:
            out.append(dict(base, time=t_e + n * h, action="override", value=v1))
        modes[ev.target] = ("override", v1)
    return out, warns


def osp_scenario(system) -> tuple[dict, list]:
    """(the scenario document, warnings)."""
    events, warns = osp_events(system)
    sc, sim = system.scenario, system.simulation
    doc = {"description": (sc.description or sc.stem) + " -- events exported by pppauv-cosim",
           "events": events,
           "end": sim.start + sim.n_steps * sim.step}
    return doc, warns


def scenario_path(ssp_path) -> Path:
    """The scenario file beside ``X.ssp``: ``X.scenario.json``."""
    p = Path(ssp_path)
    return p.with_name(p.stem + ".scenario.json")


def write_osp_scenario(system, ssp_path) -> tuple[Path | None, list]:
    """Write the scenario beside the package (atomically); (path, warnings). No events: no file
    (None) and an older file of that name is removed."""
    path = scenario_path(ssp_path)
    if not system.events:
        try:
            path.unlink()
        except OSError:
            pass
        return None, []
    doc, warns = osp_scenario(system)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=str(path.parent))
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        json.dump(doc, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)
    return path, warns


#: the documented keys (OSP "Scenario" page; scenario_parser.cpp)
OSP_ACTIONS = ("override", "bias", "reset")


def check_osp_scenario(doc) -> list:
    """Problems of a scenario document against libcosim's format (empty = valid): ``events`` a
    list; each with a number ``time``, ``model``, ``variable`` and ``action`` (given or in
    ``defaults``), action one of override/bias/reset, a ``value`` unless reset; ``end`` a
    number if present."""
    bad = []
    if not isinstance(doc, dict) or not isinstance(doc.get("events"), list):
        return ["no 'events' list"]
    dflt = doc.get("defaults") or {}
    for i, e in enumerate(doc["events"]):
        if not isinstance(e.get("time"), (int, float)) or isinstance(e.get("time"), bool):
            bad.append(f"events[{i}]: time is not a number")
        for k in ("model", "variable", "action"):
            if not isinstance(e.get(k, dflt.get(k)), str):
                bad.append(f"events[{i}]: no {k}")
        a = e.get("action", dflt.get("action"))
        if a not in OSP_ACTIONS:
            bad.append(f"events[{i}]: action {a!r} is not one of {OSP_ACTIONS}")
        if a != "reset" and "value" not in e:
            bad.append(f"events[{i}]: no value")
    if "end" in doc and not isinstance(doc["end"], (int, float)):
        bad.append("end is not a number")
    return bad
