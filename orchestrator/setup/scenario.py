"""Scenario files: TOML loading, schema and defaults, ``--set`` overrides, formation expansion.

The result is a :class:`Scenario`: plain data (no FMU is opened here). :mod:`pppauv_cosim.setup.system`
turns it into a checked system against the FMUs' modelDescriptions.

Schema (every key optional unless marked; defaults in :data:`DEFAULTS`)::

    description = "free text"
    [simulation]  start, stop, step, algorithm = "gauss-seidel" | "jacobi", output_interval,
                  seed, order = [instance names], timeout = wall-clock seconds of the run
                  (0 = none), step_timeout = wall-clock seconds of one macro step (0 = none),
                  real_time = FACTOR (pace simulated time to FACTOR x wall clock; 0 = as fast
                  as possible)
    [fmus]        NAME = "builtin:AuvPlant" | "path/relative/to/this/file.fmu"
    [instances.NAME]  fmu = "NAME in [fmus]" (required), rate = k (step every k macro steps),
                      parameters = {var = value}, start = {input = value},
                      nominal_from_plant = true (a controller), plant_scale = {group = k}
                      (a plant; both in setup/plant_match.py)
    [[connections]]      from = "inst.var", to = "inst.var", gain = 1.0, offset = 0.0
    [[connect_by_name]]  from = "inst", to = "inst", exclude = ["var", ...]
    [formation]   followers, R_f, beta_f, current_speed, current_direction, disturbance,
                  leader = {plant parameters}, initial_ranges = {x = [lo, hi], ...}, sides,
                  pattern = "wedge" | "v", min_separation (setup/formation_slots.py),
                  nominal_from_plant, plant_scale (every vehicle),
                  controller = {...}, plant = {...}, reference = {...}, disturbance_params = {...},
                  plant_fmu, controller_fmu, reference_fmu, disturbance_fmu (names in [fmus];
                  missing ones are added as the built-ins), mode = "virtual" |
                  "leader_state" (SPEC §13.1; link_fmu, follower_reference_fmu)
    [formation.link]  period, latency, range_delay, sound_speed, loss, seed, first_send,
                  quantize_position, quantize_angle, blend_time (leader_state mode)
    [outputs]     signals = ["glob over inst.var"], interval, format = "csv" | "parquet",
                  directory = "runs"
    [[events]]    time, target = "inst.var", action = override|bias|scale|ramp|reset, value,
                  duration (see :mod:`pppauv_cosim.setup.events`)
    [metrics], [plots]  settings of the results layer (keys of pppauv_cosim.defaults, e.g.
                  tol_position = 0.01); passed on as Scenario.metrics / Scenario.plots

Relative FMU paths are relative to the scenario file; ``outputs.directory`` is relative to the
current working directory.
"""
from __future__ import annotations

import copy
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ScenarioError, did_you_mean

from .formation import FORMATION_BUILTINS, _expand_formation, follower_names  # noqa: E402,F401
from .specs import (BUILTIN_PREFIX, STATE_NAMES, ByNameSpec, ConnectionSpec,  # noqa: E402,F401
                    InstanceSpec, VehicleSpec)

# ----------------------------------------------------------------------------------------------
# schema


MAX_PACED_WALL = 1e9   # wall seconds a paced run may last (simulation.real_time)


@dataclass(frozen=True)
class Field:
    kind: str  # number | int | str | bool | str_list | int_list | table | params | ranges | number_or_list
    default: Any = None
    doc: str = ""
    choices: tuple | None = None


SIMULATION = {
    "start": Field("number", 0.0, "start time [s]"),
    "stop": Field("number", 1500.0, "stop time [s]"),
    "step": Field("number", 0.01, "macro (communication) step h [s]"),
    "algorithm": Field("str", "gauss-seidel", "master algorithm", ("gauss-seidel", "jacobi")),
    "master": Field("str", "auto", "the loop that runs the algorithm: 'compiled' (C, "
                               "execution/cloop.c), 'python' (the reference) or 'auto' (compiled "
                               "when it supports the system)", ("auto", "python", "compiled")),
    "output_interval": Field("number", None, "recording interval [s] (default max(0.1, step))"),
    "seed": Field("int", 1, "seed of numpy.random.default_rng for drawn initial states"),
    "order": Field("str_list", None, "explicit Gauss-Seidel order (all instance names)"),
    "timeout": Field("number", 0.0, "wall-clock limit of the run [s], 0 = none"),
    "step_timeout": Field("number", 0.0, "wall-clock limit of one macro step (or one setup call "
                                         "of an instance) [s], 0 = none"),
    "memory_limit": Field("number", None, "resident memory of the worker process [MiB], 0 = "
                                          "none (default: half the machine's RAM)"),
    "real_time": Field("number", 0.0, "pace the run: simulated time advances at real_time x "
                                      "wall-clock time (0 = as fast as possible)"),
    "input_derivatives": Field("str", "auto", "first-order FMI input derivatives where the source "
                               "declares maxOutputDerivativeOrder >= 1 and the target "
                               "canInterpolateInputs", ("auto", "off")),
}
INSTANCE = {
    "fmu": Field("str", None, "name of an entry of [fmus] (required)"),
    "rate": Field("int", 1, "step every `rate` macro steps with h*rate"),
    "parameters": Field("params", None, "parameter values"),
    "start": Field("params", None, "start values of inputs"),
    "nominal_from_plant": Field("bool", False, "controller: copy the connected plant's own "
                                               "coefficients into nom_* (SPEC §12.2)"),
    "plant_scale": Field("params", None, "plant: scale coefficient groups mass, added_mass, "
                                         "damping, lift, restoring (0 = term missing)"),
}
CONNECTION = {
    "from": Field("str", None, "'instance.output' (required)"),
    "to": Field("str", None, "'instance.input' (required)"),
    "gain": Field("number", 1.0, "to = gain*from + offset"),
    "offset": Field("number", 0.0, "to = gain*from + offset"),
}
CONNECT_BY_NAME = {
    "from": Field("str", None, "source instance (required)"),
    "to": Field("str", None, "destination instance (required)"),
    "exclude": Field("str_list", None, "variable names not to connect"),
}
FORMATION = {
    "followers": Field("int", 2, "number of followers f1..fN"),
    "R_f": Field("number_or_list", 5.0, "formation radius [m] (one value or one per follower)"),
    "beta_f": Field("number_or_list", math.pi / 4, "formation bearing [rad] (one or per follower)"),
    "current_speed": Field("number", 0.5, "ocean current speed [m/s] (plant input start)"),
    "current_direction": Field("number", 0.5235987755982988,
                               "direction the current flows toward, from north [rad]"),
    "disturbance": Field("str", "paper63", "OceanDisturbance profile"),
    "leader": Field("params", {"x0": 60.0, "y0": 0.0, "z0": 0.0, "theta0": 0.0,
                               "psi0": math.pi / 2},
                    "plant parameters of the leader (default: on its path at t=0)"),
    "initial_ranges": Field("ranges", {"x": [55.0, 65.0], "y": [-10.0, 10.0], "z": [-1.0, 0.0],
                                       "theta": [0.0, 0.3], "psi": [0.0, 3.14159],
                                       "u": [0.0, 0.5]},
                            "follower initial states drawn uniformly (state name -> [lo, hi])"),
    "sides": Field("int_list", None, "slot side per follower, +1 starboard / -1 port "
                                     "(default +1, -1, +1, ...)"),
    "pattern": Field("str", "wedge", "slot pattern for one R_f/beta_f (formation_slots)",
                     ("wedge", "v")),
    "min_separation": Field("number", 2.0, "minimum distance between two slots [m]"),
    "nominal_from_plant": Field("bool", False, "every controller copies its plant's coefficients "
                                               "into nom_* (SPEC §12.2)"),
    "plant_scale": Field("params", None, "scale every plant's coefficient groups (mass, "
                                         "added_mass, damping, lift, restoring; 0 = missing)"),
    "controller": Field("params", None, "parameters of every PPController"),
    "plant": Field("params", None, "parameters of every AuvPlant"),
    "reference": Field("params", None, "parameters of every FormationReference"),
    "disturbance_params": Field("params", None, "parameters of every OceanDisturbance"),
    "plant_fmu": Field("str", "plant", "name in [fmus] of the plant FMU"),
    "controller_fmu": Field("str", "controller", "name in [fmus] of the controller FMU"),
    "reference_fmu": Field("str", "reference", "name in [fmus] of the reference FMU"),
    "disturbance_fmu": Field("str", "disturbance", "name in [fmus] of the disturbance FMU"),
    "mode": Field("str", "virtual", "what a follower tracks: 'virtual' (an offset of the leader's "
                  "reference, SPEC §2) or 'leader_state' (the leader's state over an acoustic "
                  "link, SPEC §13.1)", ("virtual", "leader_state")),
    "link": Field("table", None, "[formation.link]: the acoustic link of leader_state mode"),
    "link_fmu": Field("str", "link", "name in [fmus] of the AcousticLink FMU (leader_state)"),
    "follower_reference_fmu": Field("str", "follower_reference",
                                    "name in [fmus] of the FollowerReference FMU (leader_state)"),
}
#: [formation.link] (SPEC §13.1, FMU-CONTRACT §7 defaults)
LINK = {
    "period": Field("number", 2.0, "broadcast period T [s] (>= simulation.step)"),
    "latency": Field("number", 0.5, "latency L [s] (packet duration + processing)"),
    "range_delay": Field("bool", True, "add range / sound_speed to the latency"),
    "sound_speed": Field("number", 1500.0, "speed of sound [m/s]"),
    "loss": Field("number", 0.2, "probability that a packet is lost, in [0, 1]"),
    "seed": Field("int", 1, "seed of the loss draws (follower i: 1000*seed + i)"),
    "first_send": Field("number", 0.0, "send time of the first packet [s]"),
    "quantize_position": Field("number", 0.0, "position quantum [m] (0 = none)"),
    "quantize_angle": Field("number", 0.0, "angle quantum [rad] (0 = none)"),
    "blend_time": Field("number", 1.0, "blend T_b to a new packet [s], in [0, period]"),
}
OUTPUTS = {
    "signals": Field("str_list", ["*"], "glob patterns over 'instance.variable' "
                                        "('*' = every output)"),
    "interval": Field("number", None, "recording interval [s] (default simulation.output_interval)"),
    "format": Field("str", "csv", "time-series format (parquet also writes the csv)",
                    ("csv", "parquet")),
    "directory": Field("str", "runs", "folder of the run folders (relative to the cwd)"),
}
TOP = ("description", "simulation", "fmus", "instances", "connections", "connect_by_name",
       "formation", "outputs", "metrics", "plots", "sweep", "events")   # [sweep]: read by `sweep` only
RESULTS_SECTIONS = ("metrics", "plots")   # settings of the results layer (pppauv_cosim.defaults)

#: the defaults table (section -> key -> default); None = derived or required
DEFAULTS = {
    "simulation": {k: f.default for k, f in SIMULATION.items()},
    "instances.NAME": {k: f.default for k, f in INSTANCE.items()},
    "connections": {k: f.default for k, f in CONNECTION.items()},
    "connect_by_name": {k: f.default for k, f in CONNECT_BY_NAME.items()},
    "formation": {k: f.default for k, f in FORMATION.items()},
    "formation.link": {k: f.default for k, f in LINK.items()},
    "outputs": {k: f.default for k, f in OUTPUTS.items()},
}

MAX_STEPS = 200_000_000
LONG_RUN_STEPS = 20_000_000     # more macro steps than this: a warning (hours of wall time)

# ----------------------------------------------------------------------------------------------
# data


@dataclass
class SimulationSpec:
    start: float
    stop: float
    step: float
    algorithm: str
    output_interval: float
    seed: int
    order: list | None
    timeout: float
    n_steps: int = 0
    step_timeout: float = 0.0
    record_every: int = 1
    real_time: float = 0.0          # pacing factor, 0 = none (execution.pacing)
    input_derivatives: str = "auto"
    master: str = "auto"
    memory_limit: float | None = None   # MiB; None = half the RAM (execution.memory)


@dataclass
class Scenario:
    file: str                       # label used in messages
    path: Path | None               # None for dicts
    base_dir: Path
    stem: str
    simulation: SimulationSpec
    fmus: dict                      # name -> spec string
    instances: dict                 # name -> InstanceSpec (declaration order)
    connections: list
    by_name: list
    outputs: dict
    vehicles: list                  # VehicleSpec, from [formation] (else inferred by system.py)
    formation: dict | None
    description: str = ""
    overrides: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    override_keys: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)   # [metrics] settings (pppauv_cosim.defaults)
    plots: dict = field(default_factory=dict)     # [plots] settings
    events: list = field(default_factory=list)    # setup.events.EventSpec, in time order

    def error(self, key: str | None, message: str, hint: str | None = None) -> ScenarioError:
        return _error(self.file, self.override_keys, key, message, hint)

    def resolved(self) -> dict:
        """The fully resolved scenario (defaults, overrides and formation applied), JSON-able."""
        sim = self.simulation
        out = {
            "description": self.description,
            "simulation": {"start": sim.start, "stop": sim.stop, "step": sim.step,
                           "algorithm": sim.algorithm, "output_interval": sim.output_interval,
                           "seed": sim.seed, "order": sim.order, "timeout": sim.timeout,
                           "step_timeout": sim.step_timeout, "n_steps": sim.n_steps,
                           "master": sim.master, "memory_limit": sim.memory_limit},
            "fmus": dict(self.fmus),
            "instances": {n: {"fmu": i.fmu, "rate": i.rate, "parameters": dict(i.parameters),
                              "start": dict(i.start)} for n, i in self.instances.items()},
            "connections": [{"from": c.src, "to": c.dst, "gain": c.gain, "offset": c.offset}
                            for c in self.connections],
            "connect_by_name": [{"from": b.src, "to": b.dst, "exclude": list(b.exclude)}
                                for b in self.by_name],
            "formation": copy.deepcopy(self.formation),
            "outputs": dict(self.outputs),
            "metrics": dict(self.metrics),
            "plots": dict(self.plots),
            "vehicles": [v.as_dict() for v in self.vehicles],
            "overrides": list(self.overrides),
        }
        if sim.real_time:     # only when used: the resolved form of other scenarios is unchanged
            out["simulation"]["real_time"] = sim.real_time
        if self.events:
            out["events"] = [e.as_dict() for e in self.events]
        return out


# ----------------------------------------------------------------------------------------------
# helpers


def _error(file, override_keys, key, message, hint=None) -> ScenarioError:
    """A ScenarioError on ``key``; when a ``--set`` override gave that key, the error is
    attributed to the override (``--set k=v (file): key: ...``) and its fix is a ``--set``."""
    label = file
    if key and override_keys:
        for ok, text in override_keys.items():
            if key == ok or key.startswith(ok + ".") or key.startswith(ok + "["):
                shown = text if len(text) <= 100 else text[:70] + "..." + text[-20:]
                label = set_label(file, shown)
                hint = _set_hint(hint, key, ok, text)
                break
    return ScenarioError(message, file=label, key=key, hint=hint)


def set_label(file, text) -> str:
    """The label of an error in a ``--set`` override: ``--set k=v (file)``."""
    return f"--set {text} ({file})"


def _set_hint(hint, key, override_key, text):
    """A scenario-file fix rewritten for ``--set``: "write e.g. stop = 1500.0" becomes
    "write e.g. --set simulation.stop=1500.0"; "did you mean 'stop'?" on the override's own
    key gets the corrected ``--set``."""
    if not hint:
        return hint
    leaf = key.rsplit(".", 1)[-1]
    m = re.fullmatch(r"write e\.g\. ([A-Za-z_]\w*) = (.+)", hint)
    if m and m.group(1) == leaf:
        return f"write e.g. --set {key}={m.group(2)}"
    m = re.search(r"did you mean '([A-Za-z_]\w*)'\?", hint)
    if m and key == override_key:
        parent = key.rsplit(".", 1)[0] + "." if "." in key else ""
        value = text.partition("=")[2].strip()
        return f"{hint} (--set {parent}{m.group(1)}={value})"
    return hint


def _tname(v) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, int):
        return "an integer"
    if isinstance(v, float):
        return "a float"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, dict):
        return "a table"
    return f"a {type(v).__name__}"


def _show(v) -> str:
    import datetime as _dt

    if isinstance(v, (_dt.date, _dt.time)):      # TOML dates and times
        s = v.isoformat()
    else:
        s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


class _Ctx:
    def __init__(self, file, override_keys):
        self.file = file
        self.override_keys = override_keys

    def err(self, key, message, hint=None):
        return _error(self.file, self.override_keys, key, message, hint)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_value(ctx: _Ctx, key: str, f: Field, v):
    """Type-check one schema value and return it normalized."""
    k = f.kind
    if k == "number":
        if not _is_number(v):
            raise ctx.err(key, f"expected a number, got {_tname(v)} {_show(v)}",
                          f"write e.g. {key.split('.')[-1]} = {f.default if f.default is not None else 1.0}")
        v = float(v)
        if not math.isfinite(v):
            raise ctx.err(key, f"must be finite, got {v}", "give a finite number")
        return v
    if k == "int":
        if isinstance(v, float) and v.is_integer():
            return int(v)
        if not isinstance(v, int) or isinstance(v, bool):
            raise ctx.err(key, f"expected an integer, got {_tname(v)} {_show(v)}",
                          f"write e.g. {key.split('.')[-1]} = {f.default if f.default is not None else 1}")
        return v
    if k == "str":
        if not isinstance(v, str):
            raise ctx.err(key, f"expected a string, got {_tname(v)} {_show(v)}",
                          "put the value in double quotes")
        if f.choices and v not in f.choices:
            dym = did_you_mean(v, f.choices)
            raise ctx.err(key, f"'{v}' is not one of " + ", ".join(f"'{c}'" for c in f.choices),
                          dym or "pick one of them")
        return v
    if k == "bool":
        if not isinstance(v, bool):
            raise ctx.err(key, f"expected true or false, got {_tname(v)} {_show(v)}")
        return v
    if k in ("str_list", "int_list"):
        want = str if k == "str_list" else int
        if not isinstance(v, list) or not all(isinstance(x, want) and not isinstance(x, bool)
                                              for x in v):
            what = "strings" if want is str else "integers"
            raise ctx.err(key, f"expected an array of {what}, got {_show(v)}",
                          'write e.g. ["a", "b"]' if want is str else "write e.g. [1, -1]")
        return list(v)
    if k == "number_or_list":
        if _is_number(v):
            return _check_value(ctx, key, Field("number", f.default), v)
        if isinstance(v, list) and v and all(_is_number(x) for x in v):
            return [_check_value(ctx, f"{key}[{i}]", Field("number"), x) for i, x in enumerate(v)]
        raise ctx.err(key, f"expected a number or an array of numbers, got {_show(v)}")
    if k == "params":
        if not isinstance(v, dict):
            raise ctx.err(key, f"expected a table of name = value, got {_tname(v)} {_show(v)}",
                          "write e.g. " + key.split(".")[-1] + " = { k = 1.0 }")
        for name, val in v.items():
            _check_param_value(ctx, f"{key}.{name}", val)
        return dict(v)
    if k == "ranges":
        if not isinstance(v, dict):
            raise ctx.err(key, f"expected a table of state = [lo, hi], got {_show(v)}")
        out = {}
        for name, rng in v.items():
            sub = f"{key}.{name}"
            if name not in STATE_NAMES:
                raise ctx.err(sub, f"'{name}' is not a state name ({' '.join(STATE_NAMES)})",
                              did_you_mean(name, STATE_NAMES) or "use one of them")
            if (not isinstance(rng, list) or len(rng) != 2 or not all(_is_number(x) for x in rng)):
                raise ctx.err(sub, f"expected [lo, hi], got {_show(rng)}", "write e.g. [0.0, 1.0]")
            lo, hi = float(rng[0]), float(rng[1])
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise ctx.err(sub, "bounds must be finite")
            if lo > hi:
                raise ctx.err(sub, f"lower bound {lo} > upper bound {hi}", "swap them")
            out[name] = [lo, hi]
        return out
    if k == "table":
        if not isinstance(v, dict):
            raise ctx.err(key, f"expected a table, got {_tname(v)} {_show(v)}")
        return dict(v)
    raise AssertionError(k)


def _check_param_value(ctx, key, val):
    if isinstance(val, (bool, int, str)):
        return
    if isinstance(val, float):
        if not math.isfinite(val):
            raise ctx.err(key, f"must be finite, got {val}", "give a finite number")
        return
    if isinstance(val, list):
        raise ctx.err(key, f"arrays are not FMI 2.0 values, got {_show(val)}",
                      "set one scalar variable per element (e.g. k_1, k_2)")
    raise ctx.err(key, f"expected a number, boolean or string, got {_tname(val)} {_show(val)}")


def _validate_table(ctx: _Ctx, table, schema: dict, prefix: str, *, fill: bool = True,
                    required=()) -> dict:
    if not isinstance(table, dict):
        raise ctx.err(prefix, f"expected a table, got {_tname(table)} {_show(table)}",
                      f"write it as [{prefix}]" if "[" not in prefix else None)
    out = {}
    for k, v in table.items():
        key = f"{prefix}.{k}"
        if k not in schema:
            raise ctx.err(key, "unknown key",
                          did_you_mean(k, schema) or ("known keys: " + ", ".join(schema)))
        out[k] = _check_value(ctx, key, schema[k], v)
    for k in required:
        if k not in out:
            raise ctx.err(prefix, f"missing key '{k}'", f"add {k} = ... ({schema[k].doc})")
    if fill:
        for k, f in schema.items():
            if k not in out:
                out[k] = copy.deepcopy(f.default)
    return out


def _split_ref(ctx, key, ref: str):
    inst, dot, var = ref.partition(".")
    if not dot or not inst or not var:
        raise ctx.err(key, f"'{ref}' is not of the form 'instance.variable'",
                      "write e.g. \"leader_ctrl.tau_X\"")
    return inst, var


# ----------------------------------------------------------------------------------------------
# --set overrides


def parse_override(text: str):
    """``'simulation.stop=200'`` -> (['simulation', 'stop'], 200). The value is parsed as TOML;
    if it is not valid TOML it is taken as a plain string (so ``algorithm=jacobi`` works)."""
    from . import bounds

    bounds.check_override(text)
    key, eq, value = text.partition("=")
    key = key.strip()
    if not eq or not key:
        raise ScenarioError(f"'{text}' is not of the form key=value", file="--set",
                            hint="write e.g. --set simulation.stop=200")
    parts = [p.strip() for p in key.split(".")]
    if any(not p for p in parts):
        raise ScenarioError(f"'{key}' is not a dotted key", file="--set",
                            hint="write e.g. --set instances.leader.parameters.x0=3.0")
    value = value.strip()
    try:
        parsed = bounds.loads(f"v = {value}", "--set", key)["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    return parts, parsed


def _override_error_key(parts) -> str:
    out = ""
    for p in parts:
        if p.isdigit():
            out += f"[{p}]"
        else:
            out += ("." if out else "") + p
    return out


def _toml_value(v) -> str:
    """A Python value as a TOML literal (for overrides given as a dict)."""
    import json
    import math as _math

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return ("nan" if _math.isnan(v) else ("inf" if v > 0 else "-inf")) if not _math.isfinite(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise ScenarioError(f"override value {v!r} is a {type(v).__name__}", file="overrides",
                        hint="use numbers, strings, booleans, lists or tables")


def override_texts(overrides) -> list:
    """Overrides as ``'k=v'`` strings: ``overrides`` may be None, one ``'k=v'`` string, a list of
    them (as ``--set``), or a dict ``{"simulation.stop": 200, ...}`` (values as Python values)."""
    if overrides is None:
        return []
    if isinstance(overrides, str):
        return [overrides]
    if isinstance(overrides, dict):
        out = []
        for k, v in overrides.items():
            if not isinstance(k, str) or not k.strip():
                raise ScenarioError(f"override key {k!r} is not a dotted key", file="overrides",
                                    hint='write e.g. {"simulation.stop": 200}')
            out.append(f"{k}={_toml_value(v)}")
        return out
    out = []
    for text in overrides:
        if not isinstance(text, str):
            raise ScenarioError(f"override {text!r} is a {type(text).__name__}", file="overrides",
                                hint="give 'key=value' strings or a dict {key: value}")
        out.append(text)
    return out


def apply_overrides(data: dict, overrides, file: str) -> dict:
    """Apply ``--set`` overrides (see :func:`override_texts` for the accepted forms) to the raw TOML
    data; returns the map error-key -> original text (for messages)."""
    origin = {}
    for text in override_texts(overrides):
        parts, value = parse_override(text)
        cur = data
        for i, p in enumerate(parts):
            last = i == len(parts) - 1
            where = ".".join(parts[: i + 1])
            if isinstance(cur, list):
                if not p.isdigit():
                    raise ScenarioError(f"'{'.'.join(parts[:i])}' is an array; index it with a "
                                        "number", file=set_label(file, text), key=where)
                idx = int(p)
                if idx >= len(cur):
                    raise ScenarioError(f"there are only {len(cur)} entries",
                                        file=set_label(file, text), key=where,
                                        hint=f"use an index below {len(cur)}")
                if last:
                    cur[idx] = value
                else:
                    cur = cur[idx]
            elif isinstance(cur, dict):
                if last:
                    cur[p] = value
                else:
                    if p not in cur:
                        cur[p] = {}
                    cur = cur[p]
            else:
                raise ScenarioError(f"'{'.'.join(parts[:i])}' is a value, not a table",
                                    file=set_label(file, text), key=where)
        origin[_override_error_key(parts)] = text
    return origin


# ----------------------------------------------------------------------------------------------
# loading


def read_toml(path: Path, label: str) -> dict:
    from . import bounds    # issue 13: regular files, a size cap, bounded nesting

    try:
        raw = bounds.read_scenario_file(path, label)
    except FileNotFoundError:
        raise ScenarioError("scenario file not found", file=label,
                            hint="check the path") from None
    except IsADirectoryError:
        raise ScenarioError("is a directory, not a scenario file", file=label,
                            hint="give the path of a .toml file") from None
    except OSError as exc:
        raise ScenarioError(f"cannot read: {exc.strerror or exc}", file=label) from None
    except ValueError as exc:   # e.g. an embedded NUL in the path
        raise ScenarioError(f"cannot read: {exc}", file=label, hint="check the path") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"not UTF-8 text (byte {exc.start})", file=label,
                            hint="save the file as UTF-8") from None
    try:
        return bounds.loads(text, label)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"TOML syntax error: {exc}", file=label,
                            hint="fix the TOML at that line") from None


def load_scenario(source, overrides=None) -> Scenario:
    """Load, override, validate and expand a scenario.

    ``source``: path (str/Path) of a TOML file, or a dict with the same structure (relative FMU
    paths are then relative to the current directory; an extra string key ``name`` names the run
    folders, default "scenario"). ``overrides``: ``'k=v'`` strings as ``--set`` (a list), or a dict
    ``{"simulation.stop": 200}``.
    Raises :class:`ScenarioError` on every problem. An SSP package (``.ssp``, ``.ssd``) is read
    into the same dict form by :func:`pppauv_cosim.setup.ssp.scenario_dict_from_ssp`.
    """
    ssp = None
    if not isinstance(source, dict) and str(source).lower().endswith((".ssp", ".ssd")):
        from .ssp import scenario_dict_from_ssp
        ssp = str(source)          # errors name the package, not "<dict>"
        source = scenario_dict_from_ssp(source)
    if isinstance(source, dict):
        from . import bounds

        label = ssp or "<dict>"
        bounds.check_depth(source, label)
        data = copy.deepcopy(source)
        path = None
        base_dir = Path.cwd()
        stem = "scenario"
        if isinstance(data.get("name"), str):   # dicts may name their run folders
            stem = "".join(ch if ch.isalnum() or ch in "-_." else "_"
                           for ch in data.pop("name").strip()) or stem
    else:
        path = Path(source)
        label = str(source)
        data = read_toml(path, label)
        base_dir = path.resolve().parent
        stem = path.stem
    overrides = override_texts(overrides)
    override_keys = apply_overrides(data, overrides, label)
    if overrides:
        from . import bounds

        bounds.check_depth(data, f"{label} (--set)")
    ctx = _Ctx(label, override_keys)
    return _build(ctx, data, path, label, base_dir, stem, overrides, override_keys)


def _build(ctx, data, path, label, base_dir, stem, overrides, override_keys) -> Scenario:
    warnings: list[str] = []
    for k in data:
        if k not in TOP:
            raise ctx.err(k, "unknown top-level key",
                          did_you_mean(k, TOP) or ("known sections: " + ", ".join(TOP)))
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ctx.err("description", f"expected a string, got {_tname(description)}")

    # --- simulation
    sim = _validate_table(ctx, data.get("simulation", {}), SIMULATION, "simulation")
    simulation = _check_simulation(ctx, sim, warnings)

    # --- outputs
    outputs = _validate_table(ctx, data.get("outputs", {}), OUTPUTS, "outputs")
    if outputs["interval"] is None:
        outputs["interval"] = simulation.output_interval
    else:
        simulation.output_interval = outputs["interval"]
        _check_interval(ctx, simulation, "outputs.interval", warnings)
    if not outputs["directory"].strip():
        raise ctx.err("outputs.directory", "must not be empty", 'write e.g. directory = "runs"')
    if "\x00" in outputs["directory"]:
        raise ctx.err("outputs.directory", "contains a NUL character", "give a folder path")

    # --- [metrics] / [plots]: settings of the results layer, checked against its defaults table
    results = {sec: _results_section(ctx, data, sec) for sec in RESULTS_SECTIONS}

    # --- fmus
    fmus_raw = data.get("fmus", {})
    if not isinstance(fmus_raw, dict):
        raise ctx.err("fmus", f"expected a table of name = path, got {_tname(fmus_raw)}",
                      'write [fmus] and lines like plant = "builtin:AuvPlant"')
    fmus = {}
    for name, spec in fmus_raw.items():
        if not isinstance(spec, str) or not spec.strip():
            raise ctx.err(f"fmus.{name}", f"expected a path or \"builtin:NAME\", got {_show(spec)}",
                          'write e.g. plant = "builtin:AuvPlant"')
        if "\x00" in spec:
            raise ctx.err(f"fmus.{name}", f"the path {_show(spec)} contains a NUL character",
                          "give the path of a .fmu file")
        fmus[name] = spec.strip()

    # --- formation
    instances: dict[str, InstanceSpec] = {}
    by_name: list[ByNameSpec] = []
    vehicles: list[VehicleSpec] = []
    formation_conns: list[ConnectionSpec] = []
    formation = None
    if "formation" in data:
        formation = _validate_table(ctx, data["formation"], FORMATION, "formation")
        if formation["link"] is not None or formation["mode"] == "leader_state":
            formation["link"] = _validate_table(ctx, formation["link"] or {}, LINK,
                                                "formation.link")
        instances, by_name, vehicles = _expand_formation(ctx, formation, fmus, simulation.seed,
                                                         simulation.step, formation_conns)
        from .formation import link_warnings
        warnings += link_warnings(ctx.file, formation, simulation.start)

    # --- instances (explicit tables override / extend the expanded ones)
    inst_raw = data.get("instances", {})
    if not isinstance(inst_raw, dict):
        raise ctx.err("instances", f"expected tables [instances.NAME], got {_tname(inst_raw)}")
    for name, table in inst_raw.items():
        key = f"instances.{name}"
        _check_instance_name(ctx, key, name)
        t = _validate_table(ctx, table, INSTANCE, key, fill=False)
        if name in instances:
            spec = instances[name]
            if "fmu" in t:
                spec.fmu = t["fmu"]
            if "rate" in t:
                spec.rate = t["rate"]
            spec.key = key
        else:
            if "fmu" not in t:
                raise ctx.err(key, "missing key 'fmu'", "add fmu = \"NAME\" naming an entry of [fmus]")
            spec = InstanceSpec(name=name, fmu=t["fmu"], rate=t.get("rate", 1), key=key)
            instances[name] = spec
        for var, val in (t.get("parameters") or {}).items():
            spec.parameters[var] = val
            spec.param_keys[var] = f"{key}.parameters.{var}"
        for var, val in (t.get("start") or {}).items():
            spec.start[var] = val
            spec.start_keys[var] = f"{key}.start.{var}"
        for opt in ("nominal_from_plant", "plant_scale"):
            if opt in t:
                spec.options[opt] = t[opt]
                spec.option_keys[opt] = f"{key}.{opt}"
        if spec.rate < 1:
            raise ctx.err(f"{key}.rate", f"must be an integer >= 1, got {spec.rate}",
                          "rate = k steps the instance every k macro steps")
    for spec in instances.values():
        if spec.fmu not in fmus:
            k = f"{spec.key}.fmu" if spec.key.startswith("instances.") else spec.key
            raise ctx.err(k, f"'{spec.fmu}' is not an entry of [fmus]",
                          did_you_mean(spec.fmu, fmus) or
                          f"add {spec.fmu} = \"builtin:...\" or a path under [fmus]")
    if not instances:
        raise ctx.err("instances", "the scenario has no instances",
                      "add [instances.NAME] tables or a [formation] section")

    # --- connections
    conns = list(formation_conns)
    conn_raw = data.get("connections", [])
    if not isinstance(conn_raw, list):
        raise ctx.err("connections", f"expected an array of tables, got {_tname(conn_raw)}",
                      "write each connection as a [[connections]] table")
    for i, c in enumerate(conn_raw):
        key = f"connections[{i}]"
        t = _validate_table(ctx, c, CONNECTION, key, fill=False, required=("from", "to"))
        _split_ref(ctx, f"{key}.from", t["from"])
        _split_ref(ctx, f"{key}.to", t["to"])
        conns.append(ConnectionSpec(src=t["from"], dst=t["to"], gain=t.get("gain", 1.0),
                                    offset=t.get("offset", 0.0), has_gain="gain" in t, key=key))
    bn_raw = data.get("connect_by_name", [])
    if not isinstance(bn_raw, list):
        raise ctx.err("connect_by_name", f"expected an array of tables, got {_tname(bn_raw)}",
                      "write each one as a [[connect_by_name]] table")
    for i, c in enumerate(bn_raw):
        key = f"connect_by_name[{i}]"
        t = _validate_table(ctx, c, CONNECT_BY_NAME, key, fill=False, required=("from", "to"))
        by_name.append(ByNameSpec(src=t["from"], dst=t["to"], exclude=tuple(t.get("exclude") or ()),
                                  key=key))

    if simulation.order is not None:
        seen = set()
        for i, n in enumerate(simulation.order):
            if n not in instances:
                raise ctx.err(f"simulation.order[{i}]", f"'{n}' is not an instance",
                              did_you_mean(n, instances) or "list instance names")
            if n in seen:
                raise ctx.err(f"simulation.order[{i}]", f"'{n}' is listed twice",
                              "list every instance once")
            seen.add(n)
        missing = [n for n in instances if n not in seen]
        if missing:
            raise ctx.err("simulation.order", "does not list " + ", ".join(f"'{n}'" for n in missing),
                          "list every instance once (or remove order for the automatic one)")

    from .events import parse_events
    events = parse_events(ctx, data.get("events"), simulation)

    return Scenario(file=label, path=path, base_dir=base_dir, stem=stem, simulation=simulation,
                    fmus=fmus, instances=instances, connections=conns, by_name=by_name,
                    outputs=outputs, vehicles=vehicles, formation=formation,
                    description=description, overrides=overrides, warnings=warnings,
                    override_keys=override_keys, metrics=results["metrics"],
                    plots=results["plots"], events=events)


def _results_section(ctx, data, sec) -> dict:
    raw = data.get(sec, {})
    if not isinstance(raw, dict):
        raise ctx.err(sec, f"expected a table, got {_tname(raw)} {_show(raw)}",
                      f"write it as [{sec}]")
    known = None
    try:
        from .. import defaults as dmod

        known = sorted(k.split(".", 1)[1] for k in dmod.defaults if k.startswith(sec + "."))
    except Exception:
        pass
    out = {}
    for k, v in raw.items():
        key = f"{sec}.{k}"
        if known is not None and k not in known:
            raise ctx.err(key, "unknown key", did_you_mean(k, known) or
                          ("known keys: " + ", ".join(known)))
        if isinstance(v, float) and not math.isfinite(v):
            raise ctx.err(key, f"must be finite, got {v}")
        if isinstance(v, dict):
            raise ctx.err(key, f"expected a value, got a table {_show(v)}")
        if key == "metrics.windows":
            from ..defaults import check_windows

            problem = check_windows(v)
            if problem:
                raise ctx.err(key, problem, "write e.g. windows = [[0.0, 30.0], [500.0, 560.0]]")
        out[k] = v
    return out


def _check_instance_name(ctx, key, name):
    if not name or "." in name or any(ch.isspace() for ch in name):
        raise ctx.err(key, f"instance name '{name}' must be non-empty, without dots or spaces",
                      "rename it, e.g. leader_ctrl")


def _check_simulation(ctx, sim, warnings) -> SimulationSpec:
    start, stop, step = sim["start"], sim["stop"], sim["step"]
    if step <= 0.0:
        raise ctx.err("simulation.step", f"must be > 0, got {step}", "write e.g. step = 0.01")
    if stop <= start:
        raise ctx.err("simulation.stop", f"must be > start ({start}), got {stop}",
                      "increase stop or decrease start")
    span = stop - start
    if not math.isfinite(span):
        raise ctx.err("simulation.stop", f"stop - start = {stop} - ({start}) is not a finite "
                      "number", "use start and stop of a sensible size")
    if step > span:
        raise ctx.err("simulation.step", f"{step} is longer than the run ({span} s)",
                      "use a step below stop - start")
    ratio = span / step
    if not math.isfinite(span) or not math.isfinite(ratio) or ratio > MAX_STEPS:
        raise ctx.err("simulation.step", f"{step} gives {ratio:.3g} steps (limit {MAX_STEPS:.0e}) "
                      f"over stop - start = {span:.6g} s", "use a larger step or a shorter run")
    if step < 1e-12 * max(abs(start), abs(stop)):
        raise ctx.err("simulation.step", f"{step} is below the floating-point resolution of the "
                      f"times ({start} .. {stop})", "use a larger step or start nearer to 0")
    n = math.floor(ratio + 1e-9)
    if n > LONG_RUN_STEPS:
        warnings.append(f"{ctx.file}: simulation.step: {n:.3g} macro steps -- at a few hundred "
                        "microseconds each this run takes hours; set simulation.timeout to bound "
                        "it")
    end = start + n * step
    if abs(end - stop) > 1e-9 * max(1.0, abs(stop)):
        warnings.append(f"{ctx.file}: simulation.stop: stop - start = {span} is not a multiple "
                        f"of step = {step}; the run ends at {end!r}")
    if sim["seed"] < 0:
        raise ctx.err("simulation.seed", f"must be >= 0, got {sim['seed']}")
    for k in ("timeout", "step_timeout", "real_time"):
        if sim[k] < 0:
            raise ctx.err(f"simulation.{k}", f"must be >= 0 (0 = none), got {sim[k]}",
                          f"write e.g. {k} = 60")
    rt = sim["real_time"]
    if rt > 0 and not (span / rt <= MAX_PACED_WALL):
        raise ctx.err("simulation.real_time", f"{rt!r} paces stop - start = {span:.6g} s over "
                      f"{span / rt:.3g} s of wall time (limit {MAX_PACED_WALL:.0e} s)",
                      "use a factor near 1 (1 = real time, 0 = as fast as possible)")
    ml = sim["memory_limit"]
    if ml is not None and not (math.isfinite(ml) and 0 <= ml <= 1 << 40):
        raise ctx.err("simulation.memory_limit", f"must be a number of MiB >= 0 (0 = none), got "
                      f"{ml}", "write e.g. memory_limit = 4096")
    oi = sim["output_interval"]
    s = SimulationSpec(start=start, stop=stop, step=step, algorithm=sim["algorithm"],
                       output_interval=max(0.1, step) if oi is None else oi, seed=sim["seed"],
                       order=sim["order"], timeout=sim["timeout"], n_steps=n,
                       step_timeout=sim["step_timeout"], real_time=sim["real_time"],
                       input_derivatives=sim["input_derivatives"], master=sim["master"],
                       memory_limit=ml)
    _check_interval(ctx, s, "simulation.output_interval", warnings)
    return s


def _check_interval(ctx, s: SimulationSpec, key, warnings):
    oi = s.output_interval
    if oi <= 0.0:
        raise ctx.err(key, f"must be > 0, got {oi}", f"write e.g. {key.split('.')[-1]} = 0.1")
    if oi < s.step * (1 - 1e-9):
        raise ctx.err(key, f"{oi} is shorter than the step {s.step}",
                      "record at most once per step: use a multiple of simulation.step")
    ratio = oi / s.step
    n = max(1, s.n_steps)
    if not math.isfinite(ratio) or ratio > n:
        # longer than the run: the first and the last sample only
        warnings.append(f"{ctx.file}: {key}: {oi} is longer than the run; recording the first "
                        "and the last sample only")
        s.record_every = n
        return
    k = max(1, round(ratio))
    if abs(k * s.step - oi) > 1e-9 * oi:
        warnings.append(f"{ctx.file}: {key}: {oi} is not a multiple of step = {s.step}; "
                        f"recording every {k} steps ({k * s.step!r} s)")
    s.record_every = k


def builtin_name(spec: str) -> str | None:
    """'builtin:AuvPlant' -> 'AuvPlant', else None."""
    return spec[len(BUILTIN_PREFIX):].strip() if spec.startswith(BUILTIN_PREFIX) else None


def resolve_fmu_path(scenario: Scenario, spec: str) -> Path:
    p = Path(os.path.expanduser(spec))
    return p if p.is_absolute() else (scenario.base_dir / p)
