"""fmpy's FMU2Slave with its function table's signatures read once per process (issue 10 item
5): every further instance gets the table fmpy itself builds, on its own shared library."""
from __future__ import annotations

import ctypes

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave as FmpySlave

from pppauv_cosim.execution import fmu_slaves


def _make(cls, fmu, name):
    md = read_model_description(str(fmu))
    return cls(guid=md.guid, unzipDirectory=extract(str(fmu)),
               modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)


def _table(slave):
    return [(k, f.argnames, f.argtypes, f.restype) for k, f in slave._functions.items()]


def test_the_function_table_is_fmpys(fmus, monkeypatch):
    monkeypatch.setattr(fmu_slaves, "_SPECS", {})
    ref = _make(FmpySlave, fmus["OceanDisturbance"], "ref")
    first = _make(fmu_slaves.FMU2Slave, fmus["OceanDisturbance"], "first")    # fmpy's way
    assert fmu_slaves.FMU2Slave in fmu_slaves._SPECS
    again = _make(fmu_slaves.FMU2Slave, fmus["AuvPlant"], "again")            # the cached way
    assert _table(first) == _table(again) == _table(ref) and len(_table(ref)) > 30
    # the C functions are those of each instance's own library
    assert again.dll._name != first.dll._name
    own = ctypes.CDLL(again.dll._name)
    for k, f in again._functions.items():
        assert f.__name__ == k
        assert ctypes.cast(f, ctypes.c_void_p).value == ctypes.cast(getattr(own, k),
                                                                    ctypes.c_void_p).value


def test_cached_instances_run(fmus):
    slaves = [_make(fmu_slaves.FMU2Slave, fmus["OceanDisturbance"], f"d{i}") for i in range(3)]
    for s in slaves:
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        s.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
        s.terminate()
        s.freeInstance()
