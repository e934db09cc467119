"""Helpers of the native-FMU tests (test_native_reference.py, test_native_disturbance.py,
test_native_derivatives.py): one fmpy instance with a capturing logger and name-based access for
every variable type, a run loop, the modelDescription comparison with the pythonfmu twin."""
from __future__ import annotations

import atexit
import shutil
import subprocess
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException, calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

_EXTRACTED: dict = {}

#: ModelVariable attributes compared between a native FMU and its twin (every one fmpy reads)
VAR_ATTRS = ("name", "valueReference", "type", "shape", "description", "causality", "variability",
             "initial", "canHandleMultipleSetPerTimeInstant", "intermediateUpdate", "previous",
             "clocks", "declaredType", "dimensions", "dimensionValueReferences", "quantity",
             "unit", "displayUnit", "relativeQuantity", "min", "max", "nominal", "unbounded",
             "start", "derivative", "reinit", "canBeDeactivated", "priority", "aliases")


def variable_table(path):
    """(every attribute of every variable, outputs with dependencies, initial unknowns, units)."""
    md = read_model_description(str(path))

    def val(v, a):
        x = getattr(v, a, None)
        if a == "declaredType" and x is not None:
            return x.name
        if a == "aliases":
            return [y.name for y in x]
        return x

    table = [tuple((a, val(v, a)) for a in VAR_ATTRS) for v in md.modelVariables]
    outputs = [(u.variable.name, u.dependencies and [d.name for d in u.dependencies],
                u.dependenciesKind) for u in md.outputs]
    init = [(u.variable.name, u.dependencies and [d.name for d in u.dependencies])
            for u in md.initialUnknowns]
    units = sorted((u.name, repr(u.baseUnit)) for u in md.unitDefinitions)
    return table, outputs, init, units, md


class Inst:
    """One instance with a capturing logger; ``set``/``get`` by name for every variable type."""

    def __init__(self, path, name="inst", logging=False):
        path = str(path)
        if path not in _EXTRACTED:
            _EXTRACTED[path] = (read_model_description(path), extract(path))
            atexit.register(shutil.rmtree, _EXTRACTED[path][1], True)
        self.md, d = _EXTRACTED[path]
        self.var = {v.name: v for v in self.md.modelVariables}
        self.vr = {n: v.valueReference for n, v in self.var.items()}
        self.outputs = [v.name for v in self.md.modelVariables
                        if v.causality == "output" and v.type == "Real"]
        self.log: list[tuple[int, str]] = []

        def logger(env, inst, status, category, message):
            self.log.append((status, (message or b"").decode("utf-8", "replace")))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._cb = cb
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=d,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(callbacks=cb, loggingOn=logging)

    def start(self, params=None, t0=0.0):
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()
        if params:
            self.set(params)
        self.fmu.exitInitializationMode()
        return self

    def set(self, values: dict):
        for n, x in values.items():
            v = self.var[n]
            fn = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                  "Boolean": self.fmu.setBoolean, "String": self.fmu.setString}[v.type]
            fn([v.valueReference], [float(x) if v.type == "Real" else x])

    def get(self, *names):
        out = []
        for n in names:
            v = self.var[n]
            fn = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger,
                  "Boolean": self.fmu.getBoolean, "String": self.fmu.getString}[v.type]
            out += fn([v.valueReference])
        return out

    def vrs(self, *names):
        return [self.var[n].valueReference for n in names]

    def drive(self, t0, n, h=0.01):
        """n steps from t0; the Real outputs after each step."""
        vr = self.vrs(*self.outputs)
        rows = []
        for k in range(n):
            self.fmu.doStep(t0 + k * h, h)
            rows.append(self.fmu.getReal(vr))
        return rows

    def errors(self):
        return [m for s, m in self.log if s >= 3]

    def free(self):
        self.fmu.freeInstance()


def status(fn, *args):
    """FMI status of an fmpy call (fmpy raises for > fmi2Warning)."""
    try:
        fn(*args)
        return 0
    except FMICallException as exc:
        return exc.status


def run(path, n, h=0.01, params=None, t0=0.0):
    """Outputs at the start and after each of n steps of h from t0 (rows of the Real outputs)."""
    f = Inst(path).start(params, t0=t0)
    rows = [f.get(*f.outputs)] + f.drive(t0, n, h)
    f.fmu.terminate()
    f.free()
    return rows


def largest_relative_difference(a, b):
    """max |x - y| / max(|x|, 1e-300) over all rows and columns (0 when bit-identical)."""
    m = 0.0
    for ra, rb in zip(a, b, strict=True):
        for x, y in zip(ra, rb, strict=True):
            if x != y:
                m = max(m, abs(x - y) / max(abs(x), 1e-300))
    return m


def shared_library(fmu: Path, tmp: Path) -> Path:
    import zipfile
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp)
    return next((tmp / "binaries").rglob("*.so"))


def ldd(so: Path) -> str:
    return subprocess.run(["ldd", str(so)], capture_output=True, text=True).stdout
