"""Common base of the pppauv-cosim pythonfmu slaves (FMI 2.0 co-simulation).

What pythonfmu 0.7.0 does not do and this base adds (see ../shared/HOSTS.md):

* units: ``UnitDefinitions`` (each unit with its SI ``<BaseUnit>`` exponents, so a tool can check
  and convert connections) and a ``unit`` on every Real, ``min``/``max`` where declared;
* a ``DefaultExperiment`` (:data:`DEFAULT_EXPERIMENT`) a host can use as it is;
* ``<InitialUnknowns>`` in the ModelStructure, so ``fmpy validate`` is clean, and true
  ``dependencies``: ``feedthrough = False`` declares outputs that no input changes without a
  doStep, :meth:`PppauvSlave._initial_dependencies` what the outputs depend on in initialization;
* a ``pppauv-cosim`` VendorAnnotation (:meth:`PppauvSlave.annotation`): the allowed values of the
  String parameters with a fixed set (``choices``) and, for a sampled block (``sampled``), that
  its outputs after doStep(t, h) are computed from the inputs at t;
* a real get/set FMU state: the subclass lists its internal state and the base restores it
  together with every variable value (pythonfmu's default restores nothing);
* no Python exception ever crosses into the C layer from ``exit_initialization_mode`` or
  ``do_step`` (pythonfmu reports it as fmi2Fatal and a later free segfaults the host): errors are
  logged with status error and ``do_step`` returns False, which pythonfmu reports as
  fmi2Discard; every later doStep is refused the same way, naming the first error;
* an FMI call-sequence guard: doStep before initialization, a non-positive step, a non-finite
  input are refused with a logged message.

The module name is unique to this project (``pppauv_fmu_base``); it is bundled into every FMU.
"""
from __future__ import annotations

import copy
import math
import os
import sys
import traceback

from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real, Integer, Boolean, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Initial, Fmi2Status

_INF = math.inf

#: the DefaultExperiment of every block: 1000 steps of 0.01 s, so a host that derives its step
#: from it (FMPy's simulate_fmu: stepSize unless the run would exceed 1000 output points) steps
#: with stepSize itself
DEFAULT_EXPERIMENT = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.01)
#: the name of the VendorAnnotations tool entry
ANNOTATION_TOOL = "pppauv-cosim"


def _tuple_getter(names):
    """``f(dict) -> tuple`` of the values of ``names`` (an empty tuple for no names)."""
    from operator import itemgetter

    if not names:
        return lambda d: ()
    if len(names) == 1:
        n = names[0]
        return lambda d: (d[n],)
    return itemgetter(*names)

_KINDS = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_CAUS = {
    "input": Fmi2Causality.input,
    "output": Fmi2Causality.output,
    "parameter": Fmi2Causality.parameter,
    "local": Fmi2Causality.local,
}
_VARI = {
    "fixed": Fmi2Variability.fixed,
    "tunable": Fmi2Variability.tunable,
    "discrete": Fmi2Variability.discrete,
    "continuous": Fmi2Variability.continuous,
    "constant": Fmi2Variability.constant,
}


def use_this_bundle(model_file: str) -> None:
    """Call at the top of a model script, before its ``pppmath`` imports.

    pythonfmu runs every FMU in the host's one interpreter, so the bundled package (renamed
    ``pppmath_<hash>`` by the build) is imported once, from the resources folder of the first
    FMU instantiated; its submodules are found through that folder later. A host that deletes
    an FMU's extraction folder after use (``fmpy.simulate_fmu`` does) then breaks every later
    FMU needing a submodule not imported yet (ModuleNotFoundError in fmi2Instantiate). The
    package path therefore gets this FMU's own copy first (same hash = same content)."""
    pkg = sys.modules.get("pppmath")
    if pkg is None:
        return
    mine = os.path.join(os.path.dirname(os.path.abspath(model_file)), "pppmath")
    path = getattr(pkg, "__path__", None)
    if path is not None and os.path.isdir(mine) and mine not in list(path):
        path.insert(0, mine)


class ModelError(Exception):
    """An error of the model that must be reported to the host as fmi2Error (with a log line)."""


class PppauvSlave(Fmi2Slave):
    """Base slave: declare variables with :meth:`_var`, implement :meth:`_initialize` and :meth:`_step`."""

    author = "pppauv-cosim"
    license = "MIT"
    version = "0.1.0"
    default_experiment = DEFAULT_EXPERIMENT
    #: whether outputs depend directly on inputs (False: no output changes without a doStep --
    #: states, functions of time, or values sampled at the step start)
    feedthrough = True
    #: the outputs after doStep(t, h) are computed from the inputs at t and held over the step (a
    #: sampled controller): a Gauss-Seidel master passes them on within the same macro step
    sampled = False
    #: String parameter -> its allowed values (checked by the model and, from the annotation, by
    #: a host's setup)
    choices: dict = {}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._meta = {}          # name -> dict(kind, causality, unit, min, max)
        self._inputs_real = []   # names of Real inputs (checked for finiteness)
        self._phase = "instantiated"
        self._failed = None      # message of the first fatal model error
        self._start_time = 0.0
        self._vr_names = {}      # value reference -> attribute name (filled on first use)
        self._vr_lists = {}      # (kind, tuple of value references) -> tuple of names
        self._real_getters = {}  # tuple of value references -> itemgetter over __dict__
        self._real_names = {}    # tuple of value references -> tuple of Real names
        self._inputs_get = None  # itemgetter over the Real inputs (built on the first doStep)
        self._fixed_of = {}      # tuple of names -> the first fixed parameter among them, or ""

    # ------------------------------------------------------------------ declaration
    def _var(self, kind, name, causality, start, description, unit=None, vmin=None, vmax=None,
             variability=None):
        """Declare one scalar variable stored in attribute ``name`` (start value ``start``)."""
        setattr(self, name, start)
        if variability is None:
            if causality == "parameter":
                variability = "fixed"
            elif kind != "Real":
                variability = "discrete"
            else:
                variability = "continuous"
        kw = {"causality": _CAUS[causality], "description": description,
              "variability": _VARI[variability]}
        self.register_variable(_KINDS[kind](name, **kw))
        self._meta[name] = {"kind": kind, "causality": causality, "unit": unit, "min": vmin,
                            "max": vmax, "variability": variability}
        if kind == "Real" and causality == "input":
            self._inputs_real.append(name)

    def _real(self, name, causality, start, description, unit=None, vmin=None, vmax=None):
        self._var("Real", name, causality, float(start), description, unit, vmin, vmax)

    # ------------------------------------------------------------------ model description
    def to_xml(self, model_options=dict()):
        from xml.etree.ElementTree import Element, SubElement
        from pppmath.units import BASE_SYMBOLS, base_unit   # build time only (see use_this_bundle)

        root = super().to_xml(model_options)
        # UnitDefinitions right after CoSimulation (FMI 2.0 schema order)
        units = sorted({m["unit"] for m in self._meta.values() if m["unit"]})
        if units:
            ud = Element("UnitDefinitions")
            for u in units:
                exps = base_unit(u)
                if exps is None:
                    raise ValueError(f"{type(self).__name__}: unit {u!r} has no known SI base "
                                     "units (pppmath/units.py)")
                unit = SubElement(ud, "Unit", {"name": u})
                SubElement(unit, "BaseUnit", {k: str(exps[k]) for k in BASE_SYMBOLS if k in exps})
            children = list(root)
            idx = [i for i, c in enumerate(children) if c.tag == "CoSimulation"][0] + 1
            root.insert(idx, ud)
        ann = self.annotation()
        if ann is not None:     # VendorAnnotations: after DefaultExperiment, before ModelVariables
            va = Element("VendorAnnotations")
            SubElement(va, "Tool", {"name": ANNOTATION_TOOL}).append(ann)
            idx = [i for i, c in enumerate(root) if c.tag == "ModelVariables"][0]
            root.insert(idx, va)
        mv = root.find("ModelVariables")
        for sv in mv.findall("ScalarVariable"):
            meta = self._meta.get(sv.get("name"))
            if meta is None:
                continue
            child = sv[0]
            if meta["unit"]:
                child.set("unit", meta["unit"])
            if meta["min"] is not None:
                child.set("min", repr(meta["min"]))
            if meta["max"] is not None:
                child.set("max", repr(meta["max"]))
            if meta["causality"] == "output" and "start" in child.attrib:
                # outputs are calculated during initialization: no start value (FMI 2.0 table)
                del child.attrib["start"]
                sv.set("initial", "calculated")
        ms = root.find("ModelStructure")
        outs = ms.find("Outputs")
        if outs is not None and not self.feedthrough:
            for unk in outs:
                unk.set("dependencies", "")   # outputs are states or functions of time only
        if outs is not None and len(outs):
            init = SubElement(ms, "InitialUnknowns")
            deps = self._initial_dependencies()
            index = {sv.get("name"): str(k) for k, sv in
                     enumerate(mv.findall("ScalarVariable"), start=1)}
            name_of = {i: n for n, i in index.items()}
            for unk in outs:
                attrs = {"index": unk.get("index")}
                if deps is not None:
                    attrs["dependencies"] = " ".join(
                        sorted((index[n] for n in deps.get(name_of[unk.get("index")], ())), key=int))
                SubElement(init, "Unknown", attrs)
        return root

    def annotation(self):
        """The ``<Block>`` element of the pppauv-cosim VendorAnnotation, or None (nothing to say).
        Children: one ``<Choice variable= values=>`` per entry of ``choices`` (values separated
        by spaces); attribute ``sampled="true"`` for a sampled block."""
        from xml.etree.ElementTree import Element, SubElement
        if not self.choices and not self.sampled:
            return None
        el = Element("Block", {"sampled": "true" if self.sampled else "false"})
        for name, values in self.choices.items():
            SubElement(el, "Choice", {"variable": name, "values": " ".join(values)})
        return el

    def _initial_dependencies(self):
        """{output name: names it depends on in initialization mode} for every output, or None
        (undeclared: an output may depend on every known)."""
        return None

    # ------------------------------------------------------------------ FMI life cycle
    def _error(self, msg, sticky=True):
        """Log ``msg`` with status error; ``sticky``: a model error that refuses every later step
        (call-sequence errors of the host are not sticky)."""
        if sticky:
            self._failed = msg
        self.log(f"[{self.instance_name}] {msg}", Fmi2Status.error)

    # FMI 2.0 co-simulation state machine, as the native twins' framework (common/fmi2_slave.c)
    # enforces it: a call outside its states is refused with an error-status log line naming
    # the call and the state, and changes nothing. pythonfmu 0.7.0 can only answer fmi2OK (or
    # fmi2Discard for doStep) without an exception, which it would report as fmi2Fatal.
    _STATE_NAMES = {"instantiated": "instantiated", "initialization": "initialization mode",
                    "step": "step complete", "terminated": "terminated"}

    def _state(self) -> str:
        """The FMI 2.0 state: instantiated | initialization mode | step complete | error |
        terminated (error: initialization or a step failed)."""
        if self._failed is not None and self._phase != "terminated":
            return "error"
        return self._STATE_NAMES.get(self._phase, self._phase)

    def _allowed(self, fn, states) -> bool:
        st = self._state()
        if st in states:
            return True
        self._error(f"{fn} is not allowed in state '{st}' (FMI 2.0 co-simulation state machine)",
                    sticky=False)
        return False

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        if self._allowed("fmi2SetupExperiment", ("instantiated",)):
            self._start_time = float(start_time)

    def enter_initialization_mode(self):
        if self._allowed("fmi2EnterInitializationMode", ("instantiated",)):
            self._phase = "initialization"

    def exit_initialization_mode(self):
        if not self._allowed("fmi2ExitInitializationMode", ("initialization mode",)):
            return
        # pythonfmu 0.7.0 turns a Python exception into fmi2Fatal, and a later fmi2FreeInstance
        # then segfaults (measured: 5 of 5 test sessions). So the error is logged with status
        # error here and every following doStep is refused with fmi2Discard, naming it again.
        try:
            self._initialize()
            # after the model's own checks (their messages are more specific): no Real parameter
            # may be NaN or infinite, used or not (else some outputs become NaN with fmi2OK)
            for name, meta in self._meta.items():
                if meta["kind"] == "Real" and meta["causality"] == "parameter":
                    val = getattr(self, name)
                    if not math.isfinite(val):
                        raise ModelError(f"parameter {name} = {val!r} is not finite")
            self._phase = "step"
        except ModelError as exc:
            self._error(f"initialization failed: {exc}")
        except Exception as exc:  # noqa: BLE001 - report every model error
            self._error(f"initialization failed: {exc!r}")

    def do_step(self, current_time, step_size):
        # fast path: one comparison chain and one sum over the Real inputs; anything unusual
        # goes to _do_step_checked, which names the problem
        if self._failed is None and self._phase == "step" and 0.0 < step_size < _INF:
            get = self._inputs_get
            if get is None:
                get = self._inputs_get = _tuple_getter(self._inputs_real)
            x = sum(get(self.__dict__))
            if x - x == 0.0:       # all finite (inf - inf and nan - nan are nan)
                try:
                    self._step(float(current_time), float(step_size))
                except ModelError as exc:
                    self._error(f"t = {current_time!r}: {exc}")
                    return False
                except Exception as exc:  # noqa: BLE001
                    self._error(f"t = {current_time!r}: model error {exc!r}\n"
                                f"{traceback.format_exc()}")
                    return False
                return True
        return self._do_step_checked(current_time, step_size)

    def _do_step_checked(self, current_time, step_size):
        if self._failed is not None:
            self.log(f"[{self.instance_name}] doStep refused after an earlier error: {self._failed}",
                     Fmi2Status.error)
            return False
        if self._phase != "step":
            self._error(f"doStep called in phase '{self._phase}' (before exitInitializationMode)",
                        sticky=False)
            return False
        if not (step_size > 0.0) or not math.isfinite(step_size):
            self._error(f"doStep with step size {step_size!r} at t = {current_time!r}: must be > 0",
                        sticky=False)
            return False
        for name in self._inputs_real:
            val = getattr(self, name)
            if not math.isfinite(val):
                self._error(f"input '{name}' = {val!r} is not finite at t = {current_time!r}")
                return False
        try:
            self._step(float(current_time), float(step_size))
        except ModelError as exc:
            self._error(f"t = {current_time!r}: {exc}")
            return False
        except Exception as exc:  # noqa: BLE001
            self._error(f"t = {current_time!r}: model error {exc!r}\n{traceback.format_exc()}")
            return False
        return True

    def terminate(self):
        """fmi2Terminate: legal after initialization (step complete, or error)."""
        if self._allowed("fmi2Terminate", ("step complete", "error")):
            self._phase = "terminated"

    def reset(self):
        """fmi2Reset: back to the instantiated state with the start values."""
        self.__class__.__init__(self, instance_name=self.instance_name, resources=self.resources)

    # ------------------------------------------------------------------ fast value access
    def _names_of(self, vrs, kind):
        cache = self._vr_names
        out = []
        for vr in vrs:
            name = cache.get(vr)
            if name is None:
                var = self.vars.get(vr)
                if var is None or self._meta.get(var.name, {}).get("kind") != kind:
                    # pythonfmu reports the exception as an FMI error status
                    raise KeyError(f"[{self.instance_name}] no {kind} variable with value "
                                   f"reference {vr}")
                name = cache[vr] = var.name
            out.append(name)
        return out

    def _names_tuple(self, vrs, kind):
        """Names of the variables ``vrs`` (cached per list of value references: the host asks
        for the same lists every step)."""
        key = (kind, tuple(vrs))
        names = self._vr_lists.get(key)
        if names is None:
            names = self._vr_lists[key] = tuple(self._names_of(vrs, kind))
        return names

    def get_real(self, vrs):
        """fmi2GetReal: one C-level itemgetter over the attribute dict per call, cached per list
        of value references (pythonfmu's generic path checks types per call). In
        initialization mode the outputs are first computed from the values set so far (they
        are InitialUnknowns). Every Real variable holds a Python float (declared with float(),
        set from C as floats, computed by float arithmetic)."""
        if self._phase != "step":
            if self._phase == "initialization":
                self._preview()
            elif self._phase == "instantiated":     # values are returned all the same
                self._allowed("fmi2GetReal", ())
        get = self._real_getters.get(tuple(vrs))
        if get is None:
            names = self._names_tuple(vrs, "Real")
            get = self._real_getters[tuple(vrs)] = _tuple_getter(names)
        return list(get(self.__dict__))

    def set_real(self, vrs, values):
        names = self._real_names.get(tuple(vrs))
        if names is None:
            names = self._real_names[tuple(vrs)] = self._names_tuple(vrs, "Real")
        phase = self._phase
        if phase != "initialization" and (phase != "step" or self._failed is not None
                                          or self._fixed_of.get(names) != ""):
            if not self._settable("fmi2SetReal", names):     # (inputs in step: no call)
                return
        self.__dict__.update(zip(names, values))

    def _settable(self, fn, names) -> bool:
        """Outside initialization mode: a set is refused (nothing set) after initialization
        failed, after fmi2Terminate, and for a fixed parameter once initialized."""
        if not self._allowed(fn, ("instantiated", "initialization mode", "step complete")):
            return False
        if self._phase == "step":
            fixed = self._fixed_of.get(names)
            if fixed is None:
                meta = self._meta
                fixed = self._fixed_of[names] = next(
                    (n for n in names if meta[n]["causality"] == "parameter"
                     and meta[n]["variability"] == "fixed"), "")
            if fixed:
                vr = next(vr for vr, v in self.vars.items() if v.name == fixed)
                self._error(f"{fn}: '{fixed}' (value reference {vr}) is a fixed parameter: it "
                            "can only be set before fmi2ExitInitializationMode", sticky=False)
                return False
        return True

    def set_integer(self, vrs, values):
        if self._phase == "initialization" or self._settable(
                "fmi2SetInteger", self._names_tuple(vrs, "Integer")):
            super().set_integer(vrs, values)

    def set_boolean(self, vrs, values):
        if self._phase == "initialization" or self._settable(
                "fmi2SetBoolean", self._names_tuple(vrs, "Boolean")):
            super().set_boolean(vrs, values)

    def set_string(self, vrs, values):
        if self._phase == "initialization" or self._settable(
                "fmi2SetString", self._names_tuple(vrs, "String")):
            super().set_string(vrs, values)

    def get_integer(self, vrs):
        if self._phase == "initialization":
            self._preview()
        elif self._phase == "instantiated":
            self._allowed("fmi2GetInteger", ())
        g = self.__dict__
        return [int(g[n]) for n in self._names_tuple(vrs, "Integer")]

    def _preview(self):
        """Initialization mode: compute the outputs from the parameters and inputs set so far,
        without changing any state. Errors are left to exitInitializationMode."""

    # ------------------------------------------------------------------ FMU state
    def _internal_state(self):
        """Subclasses: return a JSON-serialisable copy of the internal (non-variable) state."""
        return {}

    def _restore_internal_state(self, state):
        """Subclasses: restore what :meth:`_internal_state` returned."""

    def _get_fmu_state(self):
        values = {name: getattr(self, name) for name in self._meta}
        return {
            "values": values,
            "phase": self._phase,
            "failed": self._failed,
            "internal": copy.deepcopy(self._internal_state()),
        }

    def _set_fmu_state(self, state):
        state = copy.deepcopy(state)
        for name, val in state["values"].items():
            setattr(self, name, val)
        self._phase = state["phase"]
        self._failed = state["failed"]
        self._restore_internal_state(state["internal"])

    # ------------------------------------------------------------------ to implement
    def _initialize(self):
        """Validate parameters and compute the initial outputs (exitInitializationMode)."""

    def _step(self, t, h):  # pragma: no cover - abstract
        raise NotImplementedError
