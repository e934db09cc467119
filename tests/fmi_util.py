"""A tiny fmpy loader used by the FMU tests (not the orchestrator: tests stay independent of it)."""
from __future__ import annotations

import atexit
import shutil

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

_EXTRACTED = {}


class Loaded:
    """One instantiated FMU with name-based get/set."""

    def __init__(self, path, name="inst", logging=False, params=None, start_time=0.0):
        path = str(path)
        if path not in _EXTRACTED:
            _EXTRACTED[path] = (read_model_description(path), extract(path))
            atexit.register(shutil.rmtree, _EXTRACTED[path][1], True)
        self.md, d = _EXTRACTED[path]
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=d,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(loggingOn=logging)
        self.fmu.setupExperiment(startTime=start_time)
        self.t = start_time
        self.fmu.enterInitializationMode()
        if params:
            self.set(params)

    def init(self, **params):
        if params:
            self.set(params)
        self.fmu.exitInitializationMode()
        return self

    def set(self, values: dict):
        for name, val in values.items():
            v = self.vars[name]
            vr = [v.valueReference]
            if v.type == "Real":
                self.fmu.setReal(vr, [float(val)])
            elif v.type == "Integer":
                self.fmu.setInteger(vr, [int(val)])
            elif v.type == "Boolean":
                self.fmu.setBoolean(vr, [bool(val)])
            else:
                self.fmu.setString(vr, [str(val)])

    def get(self, *names):
        out = []
        for n in names:
            v = self.vars[n]
            if v.type == "Real":
                out.append(self.fmu.getReal([v.valueReference])[0])
            elif v.type == "Integer":
                out.append(self.fmu.getInteger([v.valueReference])[0])
            elif v.type == "Boolean":
                out.append(self.fmu.getBoolean([v.valueReference])[0])
            else:
                out.append(self.fmu.getString([v.valueReference])[0])
        return out

    def step(self, h):
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
