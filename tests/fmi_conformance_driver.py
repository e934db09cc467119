"""Child process of tests/test_conformance.py: FMI 2.0 calls that may crash, run out of process.

    python fmi_conformance_driver.py FMU cases CASE [CASE ...]   one JSON line per case
    python fmi_conformance_driver.py FMU memory N                 RSS per instantiate/free cycle
    python fmi_conformance_driver.py FMU nan_every_parameter      NaN in each Real parameter

Every case uses a fresh instance through fmpy's FMU2Slave (the C API via ctypes) with a logger
that records (status, category, message). A case prints ``{"case": ..., "calls": [[what,
status], ...], "log": [...], ...}`` as soon as it is done (flushed), so a crash in case k still
reports the cases before it; the test then sees the missing line and fails that case only.
The last line is ``{"end": true}``.

An FMI 3.0 FMU (the native blocks' FMI 3.0 builds) runs through the orchestrator's
``pppauv_cosim.execution.fmu_slaves.FMU3Slave`` (fmpy's FMU3Slave behind the FMU2Slave calls used
here: setupExperiment's times reach fmi3EnterInitializationMode, getReal is fmi3GetFloat64 ...),
freed with a raw fmi3FreeInstance; the cases and their answers are the same.

The process ends with ``os._exit(0)`` after the last line: pythonfmu 0.7.0 corrupts the heap
during interpreter finalization (../shared/HOSTS.md: a use-after-free at exit); measured here,
the output-only pythonfmu FMUs abort at exit in about 4 of 10 processes *after* every FMI call
has returned. That is not an answer to an FMI call, so it is kept out of the verdicts.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException, calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
UNKNOWN_VR = 999_999

#: case -> what it does (the test documents the expected answers)
CASES = {
    "dostep_instantiated": "fmi2DoStep right after fmi2Instantiate/fmi2SetupExperiment",
    "dostep_in_init_mode": "fmi2DoStep in initialization mode",
    "dostep_after_terminate": "fmi2DoStep after fmi2Terminate",
    "get_unknown_vr": f"fmi2GetReal with value reference {UNKNOWN_VR}",
    "set_unknown_vr": f"fmi2SetReal with value reference {UNKNOWN_VR}",
    "nan_input": "fmi2SetReal(first Real input, NaN) then fmi2DoStep",
    "inf_input": "fmi2SetReal(first Real input, +inf) then fmi2DoStep",
    "negative_step": "fmi2DoStep with communicationStepSize = -0.01",
    "zero_step": "fmi2DoStep with communicationStepSize = 0",
    "nan_parameter": "fmi2SetReal(first Real parameter, NaN) in initialization mode, then "
                     "fmi2ExitInitializationMode and fmi2DoStep",
}


class Instance:
    def __init__(self, path, md, unzipdir, name="conf"):
        self.md = md
        self.log = []

        def logger(env, inst, status, category, message):
            self.log.append([int(status), (category or b"").decode("utf-8", "replace"),
                             (message or b"").decode("utf-8", "replace")[:300]])

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._cb, self._logger = cb, logger
        cls = FMU2Slave
        if md.fmiVersion == "3.0":
            from pppauv_cosim.execution.fmu_slaves import FMU3Slave as cls
        self.fmu = cls(guid=md.guid, unzipDirectory=unzipdir,
                       modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.calls = []
        self.worst = OK

    def call(self, what, fn, *args, force=False):
        """Run one fmpy call; record and return its status (fmpy raises above warning).
        After an fmi2Error or fmi2Fatal answer the FMI state machine allows (almost) nothing:
        later calls are skipped (recorded as None) unless ``force``."""
        if self.worst >= ERROR and not force:
            self.calls.append([what, None])
            return None
        try:
            fn(*args)
            st = OK
        except FMICallException as exc:
            st = exc.status
        self.calls.append([what, st])
        self.worst = max(self.worst, st)
        return st


def _vars(md, causality):
    return [v for v in md.modelVariables
            if v.causality == causality and v.type in ("Real", "Float64")]


def free_instance(f):
    """fmi2FreeInstance / fmi3FreeInstance as a raw call (no fmpy dlclose between instances)."""
    if hasattr(f, "fmu3"):
        f.fmu3.fmi3FreeInstance(f.component)
    else:
        f.fmi2FreeInstance(f.component)


def run_case(path, md, d, case):
    inst = Instance(path, md, d)
    f = inst.fmu
    out = {"case": case}
    inst.call("instantiate", f.instantiate, False, inst._cb, True)
    inst.call("setupExperiment", f.setupExperiment, None, 0.0)
    ins, pars = _vars(md, "input"), _vars(md, "parameter")
    if case in ("nan_input", "inf_input") and not ins:
        out["not_applicable"] = "the FMU has no Real inputs"
    elif case == "dostep_instantiated":
        inst.call("doStep", f.doStep, 0.0, 0.01)
    else:
        inst.call("enterInitializationMode", f.enterInitializationMode)
        if case == "dostep_in_init_mode":
            inst.call("doStep", f.doStep, 0.0, 0.01)
        if case == "nan_parameter":
            out["variable"] = pars[0].name
            inst.call("setReal(parameter, nan)", f.setReal, [pars[0].valueReference], [math.nan])
        inst.call("exitInitializationMode", f.exitInitializationMode)
        if case == "dostep_after_terminate":
            inst.call("doStep", f.doStep, 0.0, 0.01)
            inst.call("terminate", f.terminate)
            inst.call("doStep", f.doStep, 0.01, 0.01)
        elif case == "get_unknown_vr":
            inst.call("getReal(unknown vr)", f.getReal, [UNKNOWN_VR])
        elif case == "set_unknown_vr":
            inst.call("setReal(unknown vr)", f.setReal, [UNKNOWN_VR], [1.0])
        elif case in ("nan_input", "inf_input"):
            out["variable"] = ins[0].name
            val = math.nan if case == "nan_input" else math.inf
            inst.call(f"setReal(input, {val})", f.setReal, [ins[0].valueReference], [val])
            inst.call("doStep", f.doStep, 0.0, 0.01)
        elif case == "negative_step":
            inst.call("doStep", f.doStep, 0.0, -0.01)
        elif case == "zero_step":
            inst.call("doStep", f.doStep, 0.0, 0.0)
        elif case == "nan_parameter":
            inst.call("doStep", f.doStep, 0.0, 0.01)
    # the first non-OK answer, and whether the instance is still usable
    bad = [c for c in inst.calls if c[1] not in (OK, None)]
    out["answer"] = bad[0] if bad else None
    worst = inst.worst
    out["recovered"] = None
    if worst == FATAL:
        # FMI 2.0: after fmi2Fatal no function of the instance may be called any more
        out["freed"] = "not called (fmi2Fatal)"
    else:
        if worst == ERROR:
            # FMI 2.0: after fmi2Error only fmi2Reset or fmi2FreeInstance: reset, re-initialize
            # and step once to see that the instance is usable again
            ok = inst.call("reset", f.reset, force=True) == OK
            inst.worst = OK if ok else inst.worst
            ok = ok and inst.call("setupExperiment", f.setupExperiment, None, 0.0) == OK
            ok = ok and inst.call("enterInitializationMode", f.enterInitializationMode) == OK
            ok = ok and inst.call("exitInitializationMode", f.exitInitializationMode) == OK
            ok = ok and inst.call("doStep (legal)", f.doStep, 0.0, 0.01) == OK
            out["recovered"] = "after fmi2Reset" if ok else False
        elif bad and case not in ("dostep_after_terminate", "nan_input", "inf_input",
                                  "nan_parameter"):
            # a call-sequence error of the host answered with discard: the next legal call works
            if case == "dostep_instantiated":
                inst.call("enterInitializationMode", f.enterInitializationMode)
                inst.call("exitInitializationMode", f.exitInitializationMode)
            elif case == "dostep_in_init_mode":
                pass   # exitInitializationMode was called above
            out["recovered"] = inst.call("doStep (legal)", f.doStep, 0.0, 0.01) == OK
        if inst.worst < ERROR and case != "dostep_after_terminate":
            inst.call("terminate", f.terminate)
        # fmi2FreeInstance is allowed in every state but fatal (raw call: no fmpy dlclose)
        free_instance(f)
        out["freed"] = True
    out["calls"] = inst.calls
    out["log"] = inst.log
    return out


def nan_every_parameter(path, md, d):
    """For every Real parameter: NaN set in initialization mode, then exit and one doStep.
    Returns the parameters for which every call said fmi2OK and yet an output is not finite
    (a silent NaN), and the answers of the others."""
    outs = [v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type in ("Real", "Float64")]
    silent, answered, harmless = [], {}, []
    inst = Instance(path, md, d)
    f = inst.fmu
    for p in _vars(md, "parameter"):
        inst.calls, inst.worst = [], OK
        inst.call("instantiate", f.instantiate, False, inst._cb, True)
        inst.call("setupExperiment", f.setupExperiment, None, 0.0)
        inst.call("enterInitializationMode", f.enterInitializationMode)
        inst.call("setReal", f.setReal, [p.valueReference], [math.nan])
        inst.call("exitInitializationMode", f.exitInitializationMode)
        st = inst.call("doStep", f.doStep, 0.0, 0.01)
        if inst.worst == OK:
            vals = f.getReal(outs)
            (harmless if all(math.isfinite(x) for x in vals) else silent).append(p.name)
        else:
            answered[p.name] = [c for c in inst.calls if c[1] not in (OK, None)][0]
        if inst.worst < FATAL:
            free_instance(f)
    return {"nan_every_parameter": True, "silent": silent, "answered": answered,
            "harmless": harmless, "log_lines": len(inst.log)}


def rss_kb() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return -1


def memory(path, md, d, n):
    """RSS growth per instantiate/setupExperiment/init/doStep/terminate/free cycle (one loaded
    library, one callbacks struct): least-squares slope of RSS over the cycles after a warm-up."""
    inst = Instance(path, md, d)
    f = inst.fmu
    cb = inst._cb

    def cycle():
        f.instantiate(False, cb, False)
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        f.doStep(0.0, 0.01)
        f.terminate()
        free_instance(f)

    for _ in range(max(10, n // 10)):   # warm-up: imports, caches, allocator pools
        cycle()
    xs, ys = [], []
    t0 = time.perf_counter()
    every = max(1, n // 20)
    for k in range(n):
        cycle()
        if k % every == 0 or k == n - 1:
            xs.append(k)
            ys.append(rss_kb())
    wall = time.perf_counter() - t0
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
    return {"memory": True, "cycles": n, "kb_per_cycle": slope, "rss_start_kb": ys[0],
            "rss_end_kb": ys[-1], "ms_per_cycle": 1e3 * wall / n}


def main(argv):
    path, mode, *rest = argv
    md = read_model_description(path)
    d = extract(path)
    if mode == "cases":
        for case in rest:
            print(json.dumps(run_case(path, md, d, case)), flush=True)
    elif mode == "nan_every_parameter":
        print(json.dumps(nan_every_parameter(path, md, d)), flush=True)
    elif mode == "memory":
        print(json.dumps(memory(path, md, d, int(rest[0]))), flush=True)
    print(json.dumps({"end": True}), flush=True)
    sys.stdout.flush()
    os._exit(0)   # see the module docstring: skip pythonfmu's finalization heap corruption


if __name__ == "__main__":
    main(sys.argv[1:])
