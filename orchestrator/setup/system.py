"""Setup phase: a checked system structure from a :class:`~pppauv_cosim.setup.scenario.Scenario` and the
FMUs' modelDescriptions (read with ``fmpy.read_model_description``), before any FMU is
instantiated -- like OSP libcosim's system structure or fmpy's model description checks.

``build_system(scenario) -> System`` raises :class:`~pppauv_cosim.errors.ScenarioError` (one line:
file, key, fix) on the first problem and collects warnings in ``System.warnings``.

Domain feasibility checks plug in with :func:`add_feasibility_check`; a module
``orchestrator/feasibility.py``, if present, is imported before the checks run so it can register
its checks at import time.
"""
from __future__ import annotations

import fnmatch
import importlib
import importlib.util
import math
from dataclasses import dataclass, field
from typing import Any, Callable

from ..errors import ScenarioError, did_you_mean
from .fmu_files import (FmuInfo, Variable, _builtin_paths, _parse_start, read_fmu,  # noqa: F401 (re-exported)
                        sha256_file)
from .scenario import (Scenario, SimulationSpec, VehicleSpec, builtin_name, load_scenario,
                       resolve_fmu_path)

# ----------------------------------------------------------------------------------------------
# structure


@dataclass
class Setting:
    var: Variable
    value: Any             # typed for the FMI setter (float/int/bool/str)
    key: str               # scenario key it came from


@dataclass
class Instance:
    name: str
    fmu: FmuInfo
    rate: int
    parameters: list       # Setting
    starts: list           # Setting (start values of inputs)
    key: str

    @property
    def model_name(self) -> str:
        return self.fmu.model_name

    def value(self, name: str):
        """The value a parameter/input starts with: the scenario's setting, else the
        modelDescription start value (None if neither)."""
        for s in self.parameters:
            if s.var.name == name:
                return s.value
        for s in self.starts:
            if s.var.name == name:
                return s.value
        v = self.fmu.variables.get(name)
        return None if v is None else v.start

    def setting_key(self, name: str) -> str | None:
        for s in self.parameters + self.starts:
            if s.var.name == name:
                return s.key
        return None

    def variable(self, name: str) -> Variable | None:
        return self.fmu.variables.get(name)


@dataclass
class Connection:
    src: str
    src_var: Variable
    dst: str
    dst_var: Variable
    gain: float = 1.0
    offset: float = 0.0
    key: str = ""
    feedthrough: bool = True   # the source output may depend directly on the source's inputs
    delayed: bool = False      # a feedthrough link cut to break a loop (read at the step start)

    @property
    def snapshot(self) -> bool:
        """Gauss-Seidel reads this link from the snapshot at the start of the macro step (the
        source's outputs at t): links from outputs without direct feedthrough, and cut links."""
        return self.delayed or not self.feedthrough

    @property
    def src_ref(self) -> str:
        return f"{self.src}.{self.src_var.name}"

    @property
    def dst_ref(self) -> str:
        return f"{self.dst}.{self.dst_var.name}"


@dataclass
class Signal:
    instance: str
    var: Variable

    @property
    def name(self) -> str:
        return f"{self.instance}.{self.var.name}"


@dataclass
class System:
    scenario: Scenario
    simulation: SimulationSpec
    fmus: dict                  # key -> FmuInfo (only the used ones)
    instances: dict             # name -> Instance (declaration order)
    connections: list           # Connection
    order: list                 # instance names, execution order
    vehicles: list              # VehicleSpec
    signals: list               # Signal
    warnings: list
    cycle_breaks: list = field(default_factory=list)   # "a.y -> b.u" links cut to break loops
    events: list = field(default_factory=list)         # setup.events.Event, in time order
    #: connections with first-order input derivatives (see derivative_connections)
    derivative_connections: list = field(default_factory=list)
    #: the full text of warnings shown as one line: warning line -> details (metadata.json)
    warning_details: dict = field(default_factory=dict)

    @property
    def derivative_links(self) -> set:
        """(target instance, input name) of the inputs that get derivatives."""
        return {(c.dst, c.dst_var.name) for c in self.derivative_connections}

    @property
    def file(self) -> str:
        return self.scenario.file

    def error(self, key: str | None, message: str, hint: str | None = None) -> ScenarioError:
        """A ScenarioError naming the scenario file (use in feasibility checks: raise it)."""
        return self.scenario.error(key, message, hint)

    def warn(self, message: str, details: str | None = None) -> None:
        """A setup warning: ``message`` is one line (shown on screen); ``details``, if given,
        go to the run folder's metadata.json (``warning_details``) with it."""
        self.warnings.append(message)
        if details:
            self.warning_details[message] = details

    def instance(self, name: str) -> Instance:
        return self.instances[name]

    def connections_into(self, name: str) -> list:
        return [c for c in self.connections if c.dst == name]

    def connections_from(self, name: str) -> list:
        return [c for c in self.connections if c.src == name]

    def source_of(self, inst: str, var: str) -> Connection | None:
        for c in self.connections:
            if c.dst == inst and c.dst_var.name == var:
                return c
        return None

    def instances_of(self, model_name: str) -> list:
        return [i for i in self.instances.values() if i.model_name == model_name]

    @property
    def signal_names(self) -> list:
        return [s.name for s in self.signals]

    def summary(self) -> dict:
        return {
            "instances": {n: {"fmu": i.fmu.key, "model": i.model_name, "rate": i.rate}
                          for n, i in self.instances.items()},
            "order": list(self.order),
            "cycle_breaks": list(self.cycle_breaks),
            "connections": len(self.connections),
            "signals": len(self.signals),
            "vehicles": [v.as_dict() for v in self.vehicles],
        }


# ----------------------------------------------------------------------------------------------
# feasibility hook

_CHECKS: list = []   # (name, model or None, fn)


def add_feasibility_check(fn: Callable, *, model: str | None = None, name: str | None = None):
    """Register a domain check run at the end of the setup phase.

    * ``model=None``: called as ``fn(system)`` once;
    * ``model="PPController"``: called as ``fn(system, instance)`` for every instance whose
      modelName is ``model`` or its native twin (``NativePPController``, fmus.sources.NATIVE_TWINS).

    A check raises ``system.error(key, message, hint)`` to stop the run at setup (exit 2) and
    may call ``system.warn(message)``. ``instance.value(name)`` gives effective parameter values
    and ``instance.setting_key(name)`` the scenario key to name in the message.
    Registering the same function twice is a no-op. Returns ``fn`` (usable as a decorator).
    """
    label = name or getattr(fn, "__qualname__", repr(fn))
    for _, m, f in _CHECKS:
        if f is fn and m == model:
            return fn
    _CHECKS.append((label, model, fn))
    return fn


def remove_feasibility_check(fn: Callable) -> None:
    _CHECKS[:] = [c for c in _CHECKS if c[2] is not fn]


def _load_plugins():
    mod = "pppauv_cosim.setup.feasibility"
    try:
        if importlib.util.find_spec(mod) is None:
            return
    except (ImportError, ValueError):
        return
    try:
        importlib.import_module(mod)
    except Exception as exc:  # a broken plugin must not give a traceback
        raise ScenarioError(f"cannot import {mod}: {type(exc).__name__}: {exc}",
                            file="orchestrator/feasibility.py") from None


def _run_feasibility(system: System):
    _load_plugins()
    for label, model, fn in list(_CHECKS):
        try:
            if model is None:
                fn(system)
            else:
                from ..fmus.sources import model_family

                for inst in system.instances.values():
                    if model_family(inst.model_name) == model:
                        fn(system, inst)
        except ScenarioError:
            raise
        except Exception as exc:
            raise system.error(None, f"feasibility check {label} failed with "
                               f"{type(exc).__name__}: {exc}",
                               "this is a bug in the check; please report it") from None


# ----------------------------------------------------------------------------------------------
# values


def _coerce(var: Variable, value, err):
    """Check a scenario value against a variable's type and bounds; return the typed value."""
    t = var.type
    if t == "Real":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise err(f"'{var.name}' is Real; got {type(value).__name__} {value!r}",
                      "give a number")
        value = float(value)
        if not math.isfinite(value):
            raise err(f"'{var.name}' must be finite, got {value}", "give a finite number")
    elif t == "Integer":
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise err(f"'{var.name}' is Integer; got {type(value).__name__} {value!r}",
                      "give an integer")
        if not -2**31 <= value < 2**31:
            raise err(f"'{var.name}' = {value} does not fit a 32-bit FMI Integer")
    elif t == "Enumeration":
        if isinstance(value, str) and var.items:
            if value not in var.items:
                raise err(f"'{value}' is not an item of '{var.name}'",
                          did_you_mean(value, var.items) or
                          ("items: " + ", ".join(var.items)))
            value = var.items[value]
        if isinstance(value, bool) or not isinstance(value, int):
            raise err(f"'{var.name}' is an Enumeration; got {value!r}",
                      "give an item name or its integer value")
    elif t == "Boolean":
        if not isinstance(value, bool):
            raise err(f"'{var.name}' is Boolean; got {type(value).__name__} {value!r}",
                      "write true or false")
    elif t == "String":
        if not isinstance(value, str):
            raise err(f"'{var.name}' is a String; got {type(value).__name__} {value!r}",
                      "put the value in double quotes")
    else:
        raise err(f"'{var.name}' has unsupported type {t}")
    if t in ("Real", "Integer", "Enumeration"):
        if var.min is not None and value < var.min:
            raise err(f"{value!r} is below the declared min {var.min:g} of '{var.name}'"
                      f"{' [' + var.unit + ']' if var.unit else ''}",
                      f"use a value in [{_fmt(var.min)}, {_fmt(var.max)}]")
        if var.max is not None and value > var.max:
            raise err(f"{value!r} is above the declared max {var.max:g} of '{var.name}'"
                      f"{' [' + var.unit + ']' if var.unit else ''}",
                      f"use a value in [{_fmt(var.min)}, {_fmt(var.max)}]")
    return value


def _fmt(x):
    return "..." if x is None else f"{x:g}"


def _var_dym(name, fmu: FmuInfo, causalities=None):
    cands = [v.name for v in fmu.variables.values()
             if causalities is None or v.causality in causalities]
    # a variable of the wanted causality first, also a looser match ('xo' -> 'x0'), before any
    # variable at all (which could not be used there)
    return (did_you_mean(name, cands) or did_you_mean(name, cands, cutoff=0.5)
            or did_you_mean(name, list(fmu.variables)))


# ----------------------------------------------------------------------------------------------
# build


def build_system(scenario: Scenario, log=None) -> System:
    """Check the scenario against the FMUs and return the :class:`System` (see module doc)."""
    log = log or (lambda *a, **k: None)
    warnings = list(scenario.warnings)
    sim = scenario.simulation

    # --- FMUs (only those an instance uses)
    used = []
    for inst in scenario.instances.values():
        if inst.fmu not in used:
            used.append(inst.fmu)
    for key in scenario.fmus:
        if key not in used:
            warnings.append(f"{scenario.file}: fmus.{key}: not used by any instance")
    builtins = []
    paths = {}
    for key in used:
        spec = scenario.fmus[key]
        b = builtin_name(spec)
        if b is not None:
            if not b:
                raise scenario.error(f"fmus.{key}", "'builtin:' needs a name",
                                     'write e.g. "builtin:AuvPlant"')
            builtins.append((key, b))
        else:
            paths[key] = resolve_fmu_path(scenario, spec)
    if builtins:
        paths.update(_builtin_paths(builtins, scenario, log))
    fmus = {}
    for key in used:
        spec = scenario.fmus[key]
        b = builtin_name(spec)

        def err(message, hint=None, _key=key):
            return scenario.error(f"fmus.{_key}", message, hint)

        info = read_fmu(key, spec, paths[key], b, err)
        if info.validation_warning:
            warnings.append(f"{scenario.file}: fmus.{key}: modelDescription.xml does not validate "
                            f"({info.validation_warning[:200]}); continuing")
        fmus[key] = info

    # --- instances
    instances = {}
    for name, spec in scenario.instances.items():
        fmu = fmus[spec.fmu]
        params, starts = [], []
        for var_name, value in spec.parameters.items():
            key = spec.param_keys.get(var_name, f"{spec.key}.parameters.{var_name}")
            var = fmu.variables.get(var_name)
            if var is None:
                raise scenario.error(key, f"'{var_name}' is not a variable of {fmu.model_name} "
                                     f"(instance '{name}')",
                                     _var_dym(var_name, fmu, ("parameter",)) or
                                     "see the FMU's parameters with `fmpy info`")
            if var.causality != "parameter" or var.variability == "constant":
                if var.causality == "input":
                    hint = f"it is an input: set it under instances.{name}.start or connect it"
                elif var.variability == "constant":
                    hint = "it is a constant and cannot be set"
                else:
                    hint = f"it is {_article(var.causality)} and cannot be set"
                raise scenario.error(key, f"causality mismatch: '{var_name}' of {fmu.model_name} "
                                     f"is {_article(var.causality)}, not a parameter", hint)
            value = _coerce(var, value, lambda m, h=None, k=key: scenario.error(k, m, h))
            allowed = fmu.choices.get(var_name)
            if allowed and value not in allowed:
                raise scenario.error(key, f"{var_name} = {value!r} is not a choice of "
                                     f"{fmu.model_name}", "use one of "
                                     + ", ".join(repr(a) for a in allowed)
                                     + "".join("; " + d for d in
                                               [did_you_mean(str(value), allowed)] if d))
            params.append(Setting(var, value, key))
        for var_name, value in spec.start.items():
            key = spec.start_keys.get(var_name, f"{spec.key}.start.{var_name}")
            var = fmu.variables.get(var_name)
            if var is None:
                raise scenario.error(key, f"'{var_name}' is not a variable of {fmu.model_name} "
                                     f"(instance '{name}')",
                                     _var_dym(var_name, fmu, ("input",)) or
                                     "see the FMU's inputs with `fmpy info`")
            if var.causality != "input":
                hint = (f"set it under instances.{name}.parameters" if var.causality == "parameter"
                        else "only inputs take start values here")
                raise scenario.error(key, f"causality mismatch: '{var_name}' of {fmu.model_name} "
                                     f"is {_article(var.causality)}, not an input", hint)
            value = _coerce(var, value, lambda m, h=None, k=key: scenario.error(k, m, h))
            starts.append(Setting(var, value, key))
        instances[name] = Instance(name=name, fmu=fmu, rate=spec.rate, parameters=params,
                                   starts=starts, key=spec.key)

    # --- connections
    connections: list[Connection] = []
    taken: dict = {}   # (dst inst, var name) -> key

    def resolve(ref, key, role):
        inst_name, _, var_name = ref.partition(".")
        inst = instances.get(inst_name)
        if inst is None:
            raise scenario.error(key, f"'{inst_name}' is not an instance",
                                 did_you_mean(inst_name, instances) or
                                 ("instances: " + ", ".join(instances)))
        var = inst.fmu.variables.get(var_name)
        if var is None:
            want = ("output",) if role == "from" else ("input",)
            raise scenario.error(key, f"'{ref}' is not a variable of {inst.model_name}",
                                 _var_dym(var_name, inst.fmu, want) or
                                 f"its {want[0]}s: " + _names(inst.fmu, want[0]))
        return inst, var

    def add(src: Instance, sv: Variable, dst: Instance, dv: Variable, gain, offset, has_gain, key):
        sref, dref = f"{src.name}.{sv.name}", f"{dst.name}.{dv.name}"
        if sv.causality != "output":
            if sv.causality == "input":
                raise scenario.error(key, f"'{sref}' is an input of {src.model_name}; a connection "
                                     "starts at an output", "swap from and to, or pick an output")
            raise scenario.error(key, f"causality mismatch: '{sref}' is {_article(sv.causality)}"
                                 f" of {src.model_name}; a connection starts at an output",
                                 "pick an output as 'from'")
        if dv.causality != "input":
            if dv.causality == "output":
                raise scenario.error(key, f"output-to-output: '{dref}' is an output of "
                                     f"{dst.model_name}", "connect to an input")
            raise scenario.error(key, f"causality mismatch: '{dref}' is {_article(dv.causality)}"
                                 f" of {dst.model_name}, not an input",
                                 f"set it under instances.{dst.name}.parameters instead"
                                 if dv.causality == "parameter" else "connect to an input")
        dkey = (dst.name, dv.name)
        if dkey in taken:
            raise scenario.error(key, f"input '{dref}' is connected twice (also by {taken[dkey]})",
                                 "remove one of the two connections")
        st = "Integer" if sv.type == "Enumeration" else sv.type
        dt = "Integer" if dv.type == "Enumeration" else dv.type
        for ref, t in ((sref, sv.type), (dref, dv.type)):
            if t not in ("Real", "Integer", "Enumeration", "Boolean", "String"):
                raise scenario.error(key, f"'{ref}' is {t}, a type pppauv-cosim does not "
                                     "connect", "connect Real (FMI 3.0 Float64), Integer (Int32), "
                                     "Boolean or String variables")
        if st != dt:
            raise scenario.error(key, f"type mismatch: '{sref}' is {sv.type}, '{dref}' is {dv.type}",
                                 "connect variables of the same type")
        if st == "String":
            raise scenario.error(key, f"String connections are not supported ('{sref}')",
                                 "connect Real, Integer or Boolean variables")
        if st != "Real" and (gain != 1.0 or offset != 0.0):
            raise scenario.error(key, f"gain/offset need Real variables; '{sref}' is {sv.type}",
                                 "remove gain and offset")
        if sv.unit and dv.unit and not has_gain:
            _check_units(scenario, key, sref, sv, src.fmu, dref, dv, dst.fmu)
        taken[dkey] = key
        connections.append(Connection(src.name, sv, dst.name, dv, gain, offset, key,
                                      feedthrough=sv.name not in src.fmu.no_feedthrough))

    for c in scenario.connections:
        s_inst, s_var = resolve(c.src, f"{c.key}.from", "from")
        d_inst, d_var = resolve(c.dst, f"{c.key}.to", "to")
        add(s_inst, s_var, d_inst, d_var, c.gain, c.offset, c.has_gain, c.key)

    for b in scenario.by_name:
        for role, n in (("from", b.src), ("to", b.dst)):
            if n not in instances:
                k = f"{b.key}.{role}" if b.key.startswith("connect_by_name") else b.key
                raise scenario.error(k, f"'{n}' is not an instance",
                                     did_you_mean(n, instances) or
                                     ("instances: " + ", ".join(instances)))
        src, dst = instances[b.src], instances[b.dst]
        for ex in b.exclude:
            if ex not in src.fmu.variables and ex not in dst.fmu.variables:
                raise scenario.error(f"{b.key}.exclude", f"'{ex}' is a variable of neither "
                                     f"'{b.src}' nor '{b.dst}'",
                                     _var_dym(ex, src.fmu) or _var_dym(ex, dst.fmu) or
                                     "list variable names")
        d_inputs = {v.name: v for v in dst.fmu.inputs()}
        n_made = 0
        n_matched = 0
        for sv in src.fmu.outputs():
            dv = d_inputs.get(sv.name)
            if dv is None or sv.name in b.exclude:
                continue
            n_matched += 1
            if (dst.name, dv.name) in taken and taken[(dst.name, dv.name)].startswith("connections["):
                continue   # an explicit connection wins over a by-name one
            add(src, sv, dst, dv, 1.0, 0.0, False, f"{b.key} ({sv.name})")
            n_made += 1
        if n_matched == 0:
            raise scenario.error(b.key, f"no output of '{b.src}' ({src.model_name}) has the name of "
                                 f"an input of '{b.dst}' ({dst.model_name})",
                                 "connect them explicitly with [[connections]]")

    # --- unconnected inputs (warning)
    for inst in instances.values():
        started = {s.var.name for s in inst.starts}
        free = [v.name for v in inst.fmu.inputs()
                if (inst.name, v.name) not in taken and v.name not in started]
        if free:
            warnings.append(f"{scenario.file}: {inst.key}: inputs of '{inst.name}' left "
                            f"unconnected (held at their start values): {', '.join(free)}")

    # --- vehicles
    vehicles = list(scenario.vehicles) or infer_vehicles(instances, connections)
    for v in vehicles:
        for role in ("plant", "controller", "reference", "disturbance"):
            n = getattr(v, role)
            if n is not None and n not in instances:
                raise scenario.error("formation", f"vehicle '{v.name}': {role} '{n}' is not an "
                                     "instance", "do not remove expanded formation instances")

    # --- order
    breaks: list = []
    if sim.order is not None:
        order = list(sim.order)
    else:
        order = compute_order(list(instances), connections, {v.plant for v in vehicles},
                              breaks, warnings, scenario.file)

    # --- signals
    signals = resolve_signals(scenario, instances, warnings)

    # --- events (setup.events: targets, causality/variability, values, conflicts)
    from .events import resolve_events
    events = resolve_events(scenario, instances, connections, vehicles, warnings)

    system = System(scenario=scenario, simulation=sim, fmus=fmus, instances=instances,
                    connections=connections, order=order, vehicles=vehicles, signals=signals,
                    warnings=warnings, cycle_breaks=breaks, events=events,
                    derivative_connections=derivative_connections(connections, instances, sim))
    from .formation_slots import check_slot_separation
    from .plant_match import apply_plant_match
    system.setting_type = Setting
    apply_plant_match(system)          # nominal_from_plant, plant_scale, inverse-model warnings
    check_slot_separation(system)      # formation slots distinct (SPEC §2)
    _run_feasibility(system)
    return system


def fmu_capability(fmu, name: str, default=None):
    """A CoSimulation capability flag of an FMU's modelDescription (e.g.
    ``maxOutputDerivativeOrder``, ``canInterpolateInputs``), ``default`` if unknown."""
    md = getattr(fmu, "model_description", None)
    cs = getattr(md, "coSimulation", None) if md is not None else None
    return getattr(cs, name, default) if cs is not None else default


def derivative_connections(connections, instances, sim) -> list:
    """The Real connections on which the master passes first-order input derivatives (issue 12
    item 2): the source FMU declares ``maxOutputDerivativeOrder >= 1`` and the target FMU
    ``canInterpolateInputs = true``; none when ``simulation.input_derivatives = "off"``."""
    if getattr(sim, "input_derivatives", "auto") == "off":
        return []
    out = []
    for c in connections:
        if c.src_var.type != "Real" or c.dst_var.type != "Real":
            continue
        src, dst = instances.get(c.src), instances.get(c.dst)
        if src is None or dst is None:
            continue
        try:
            order = int(fmu_capability(src.fmu, "maxOutputDerivativeOrder", 0) or 0)
        except (TypeError, ValueError):
            order = 0
        if str(getattr(dst.fmu, "fmi_version", "2.0")).startswith("3"):
            continue            # FMI 3.0 has no input derivatives (fmi3SetInputDerivatives)
        if order >= 1 and bool(fmu_capability(dst.fmu, "canInterpolateInputs", False)):
            out.append(c)
    return out


def _article(word: str) -> str:
    return ("an " if word[:1] in "aeiou" else "a ") + word


def _names(fmu: FmuInfo, causality: str) -> str:
    ns = [v.name for v in fmu.variables.values() if v.causality == causality]
    s = ", ".join(ns[:12]) + (", ..." if len(ns) > 12 else "")
    return s or "none"


def infer_vehicles(instances: dict, connections: list) -> list:
    """Vehicles from controller -> plant ``tau_*`` connections (non-formation scenarios)."""
    pairs = []
    for c in connections:
        if c.dst_var.name.startswith("tau_") and (c.src, c.dst) not in pairs:
            pairs.append((c.src, c.dst))
    out = []
    for ctrl, plant in pairs:
        ref = next((c.src for c in connections if c.dst == ctrl and c.dst_var.name.endswith(
            ("_d", "_d_dot", "_d_ddot")) and c.src != plant), None)
        dist = next((c.src for c in connections if c.dst == plant
                     and c.dst_var.name.startswith("dist_")), None)
        out.append(VehicleSpec(name=plant, plant=plant, controller=ctrl, reference=ref,
                               disturbance=dist))
    return out


def _check_units(scenario, key, sref, sv, sfmu, dref, dv, dfmu):
    """A connection between two units: the same when both FMUs declare them with equal SI
    BaseUnits (exponents, factor, offset), whatever their names; without BaseUnits, when the
    names are equal. Else one line naming both units and the gain (and offset) that converts."""
    a = (getattr(sfmu, "base_units", None) or {}).get(sv.unit)
    b = (getattr(dfmu, "base_units", None) or {}).get(dv.unit)
    if a is not None and b is not None:
        if a == b:
            return
        what = f"unit mismatch: '{sref}' is in {sv.unit}, '{dref}' in {dv.unit}"
        if a[0] != b[0]:
            raise scenario.error(key, what + " (other SI base units)",
                                 "connect variables of the same quantity, or add gain = <factor> "
                                 "to force it (an explicit gain, even 1.0, accepts the connection)")
        gain = a[1] / b[1]
        offset = (a[2] - b[2]) / b[1]
        raise scenario.error(key, what + " (same SI base units, other scale)",
                             f"add gain = {gain!r}" + (f", offset = {offset!r}" if offset else "")
                             + " to convert")
    if sv.unit != dv.unit:
        raise scenario.error(key, f"unit mismatch: '{sref}' is in {sv.unit}, '{dref}' in "
                             f"{dv.unit}", "add gain = <factor> to convert (an explicit "
                             "gain, even 1.0, accepts the connection)")


def compute_order(names: list, connections: list, plants: set, breaks: list, warnings: list,
                  file: str) -> list:
    """Gauss-Seidel order (see docs/ARCHITECTURE.md, "Timing of the master").

    A link from an output without direct feedthrough (ModelStructure ``dependencies=""``: plant
    states, functions of time) is read from the snapshot at the start of the macro step whatever
    the order, so only feedthrough links constrain the order. The order is the topological order
    of all links (sources first) that keeps the declaration order where it can; in a loop the
    non-feedthrough links are dropped first.
    A loop of feedthrough links is cut (the cut links become snapshot links, ``delayed``): at the
    links leaving a vehicle's plant if the loop has one, else at the links whose source comes last
    in the declaration order (with a warning)."""
    import heapq

    idx = {n: i for i, n in enumerate(names)}
    # every link orders (sources first: reference, disturbance -> controller -> plant) but only
    # feedthrough links must: in a loop the others are dropped first, silently
    active = [c for c in connections if c.src != c.dst]
    indeg = {n: 0 for n in names}
    out_links = {n: [] for n in names}
    for c in active:
        indeg[c.dst] += 1
        out_links[c.src].append(c)
    heap = [idx[n] for n in names if indeg[n] == 0]
    heapq.heapify(heap)
    order, placed = [], set()
    live = set(map(id, active))

    def drop(c):
        live.discard(id(c))
        indeg[c.dst] -= 1
        if indeg[c.dst] == 0:
            heapq.heappush(heap, idx[c.dst])

    while len(order) < len(names):
        if heap:
            n = names[heapq.heappop(heap)]
            order.append(n)
            placed.add(n)
            for c in out_links[n]:
                if id(c) in live:
                    drop(c)
            continue
        loop = [c for c in active if id(c) in live and c.src not in placed]
        soft = [c for c in loop if not c.feedthrough]
        if soft:
            for c in soft:
                drop(c)
            continue
        cut = [c for c in loop if c.src in plants]
        if not cut:
            last = max((c.src for c in loop), key=lambda n: idx[n])
            cut = [c for c in loop if c.src == last]
            warnings.append(
                f"{file}: simulation.order: the feedthrough connections form a loop; it is cut at "
                + ", ".join(f"'{c.src_ref} -> {c.dst_ref}'" for c in cut)
                + " (read from the start of each step, as in Jacobi); set simulation.order to "
                "choose another cut")
        for c in cut:
            c.delayed = True
            breaks.append(f"{c.src_ref} -> {c.dst_ref}")
            drop(c)
    return order


def resolve_signals(scenario: Scenario, instances: dict, warnings: list) -> list:
    recordable = ("Real", "Integer", "Boolean", "Enumeration")
    out, seen = [], set()
    for i, pat in enumerate(scenario.outputs["signals"]):
        key = f"outputs.signals[{i}]"
        if any(ch in pat for ch in "*?["):
            n = 0
            for inst in instances.values():
                for v in inst.fmu.variables.values():
                    if v.causality != "output" or v.type not in recordable:
                        continue
                    ref = f"{inst.name}.{v.name}"
                    if fnmatch.fnmatchcase(ref, pat):
                        n += 1
                        if ref not in seen:
                            seen.add(ref)
                            out.append(Signal(inst.name, v))
            if n == 0:
                warnings.append(f"{scenario.file}: {key}: '{pat}' matches no output")
        else:
            inst_name, _, var_name = pat.partition(".")
            inst = instances.get(inst_name)
            v = inst.fmu.variables.get(var_name) if inst else None
            if v is None:
                hint = (did_you_mean(inst_name, instances) if inst is None
                        else _var_dym(var_name, inst.fmu))
                warnings.append(f"{scenario.file}: {key}: requested signal '{pat}' does not exist"
                                f"{'; ' + hint if hint else ''}; not recorded")
                continue
            if v.type not in recordable:
                warnings.append(f"{scenario.file}: {key}: '{pat}' is a {v.type}; not recorded")
                continue
            if pat not in seen:
                seen.add(pat)
                out.append(Signal(inst.name, v))
    return out


def check_scenario(source, overrides=None, log=None) -> System:
    """load_scenario + build_system."""
    return build_system(load_scenario(source, overrides), log=log)
