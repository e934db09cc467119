"""Execution: fmpy's ``FMU2Slave`` without its per-instance cost of reading the FMI function
signatures (issue 10 item 5).

fmpy builds the ctypes function table of every instance from the Python signatures of its
``fmi2*`` methods (``inspect.signature`` of ~45 methods: ~1 ms per instance, 12 ms for the
3-vehicle formation's 12 instances). The table depends on the class only, not on the FMU:
:class:`FMU2Slave` lets fmpy build it once per process and class, then gives each further
instance the same argument names, argument types and result types on the C functions of its own
shared library (``getattr(dll, name)``, as fmpy does) -- the same ``_functions`` as fmpy's.
Where fmpy does not work that way (another version), it is plain fmpy.

:class:`FMU3Slave` runs an FMI 3.0 Co-Simulation FMU (fmpy's ``FMU3Slave``) behind the same
interface; :func:`slave_class` picks the class of an FMU's FMI version.

May import: fmpy.
"""
from __future__ import annotations

from fmpy.fmi2 import FMU2Slave as _FmpySlave

_SPECS: dict = {}      # class -> [(name, argnames, argtypes, restype)] as fmpy computed them


class FMU2Slave(_FmpySlave):
    """``fmpy.fmi2.FMU2Slave`` with the function table's signatures computed once per process."""

    def _loadFunctions(self) -> None:
        cls = type(self)
        spec = _SPECS.get(cls)
        if spec is None:
            super()._loadFunctions()
            funcs = getattr(self, "_functions", None)
            if isinstance(funcs, dict) and funcs and all(
                    hasattr(f, "argnames") for f in funcs.values()):
                _SPECS[cls] = [(name, f.argnames, f.argtypes, f.restype)
                               for name, f in funcs.items()]
            return
        for name, argnames, argtypes, restype in spec:
            c_fun = getattr(self.dll, name)
            c_fun.argnames = argnames
            c_fun.argtypes = argtypes
            c_fun.restype = restype
            self._functions[name] = c_fun


class FMU3Slave:
    """An FMI 3.0 Co-Simulation FMU (``fmpy.fmi3.FMU3Slave``) behind the FMU2Slave interface the
    master and its hot loop use, so FMI 2.0 and FMI 3.0 instances run in one system:

    * ``instantiate(visible, callbacks, loggingOn)``: the FMU's log messages go to
      ``callbacks.logger`` (the master's FMI 2.0 logger) with this instance's name;
      ``setupExperiment(startTime, stopTime)`` keeps the times for
      ``enterInitializationMode`` (FMI 3.0 passes them there);
    * ``getReal``/``setReal`` ... map to Float64, Int32, Boolean and String;
    * ``_functions`` holds callables with the FMI 2.0 signatures the hot loop calls
      (``fmi2GetReal(c, vr, n, values)``, ``fmi2DoStep(c, t, h, noSet)``,
      ``fmi2GetRealOutputDerivatives``, ...) on the FMI 3.0 C functions (Booleans converted);
      each names the ``cl3_*`` function of execution/cloop.c that makes the same FMI 3.0 call in
      C, so the compiled loop (:mod:`.cloop`) runs FMI 3.0 instances too (``fmi3_functions``:
      the C functions it calls);
    * FMU state: ``getFMUstate``/``setFMUstate``/``freeFMUstate``/``serializeFMUstate``/
      ``deSerializeFMUstate`` on the FMI 3.0 ones.

    FMI 3.0 has no input derivatives: ``fmi2SetRealInputDerivatives`` is absent from
    ``_functions`` (setup never plans them for an FMI 3.0 target)."""

    fmi_version = 3

    def __init__(self, guid, unzipDirectory, modelIdentifier, instanceName):
        from fmpy.fmi3 import FMU3Slave as _Fmpy3

        self.fmu3 = _Fmpy3(guid=guid, unzipDirectory=unzipDirectory,
                           modelIdentifier=modelIdentifier, instanceName=instanceName)
        self.instanceName = instanceName
        self.dll = self.fmu3.dll
        self.component = None
        self._functions: dict = {}
        self._times = (0.0, None)

    # fmpy's call wrapper (pppauv_cosim.execution.slots.watch_fmpy_calls wraps it)
    @property
    def _call(self):
        return self.fmu3._call

    @_call.setter
    def _call(self, fn):
        self.fmu3._call = fn

    def instantiate(self, visible=False, callbacks=None, loggingOn=False):
        logger = getattr(callbacks, "logger", None)
        name = self.instanceName.encode("utf-8")

        def log_message(env, status, category, message):
            if logger:
                logger(None, name, status, category, message)

        self.fmu3.instantiate(visible=visible, loggingOn=loggingOn, logMessage=log_message)
        self.component = self.fmu3.component
        self._bind()

    def _bind(self) -> None:
        import ctypes

        from fmpy.fmi3 import fmi3Boolean, fmi3Float64

        f = self.fmu3._functions
        g64, s64 = f["fmi3GetFloat64"], f["fmi3SetFloat64"]
        g32, s32 = f["fmi3GetInt32"], f["fmi3SetInt32"]
        gb, sb = f["fmi3GetBoolean"], f["fmi3SetBoolean"]
        gd, ds = f["fmi3GetOutputDerivatives"], f["fmi3DoStep"]
        flags = [fmi3Boolean(), fmi3Boolean(), fmi3Boolean()]
        last = fmi3Float64()
        refs = [ctypes.byref(x) for x in flags] + [ctypes.byref(last)]
        bools: dict = {}

        def tmp(n):
            b = bools.get(n)
            if b is None:
                b = bools[n] = (fmi3Boolean * max(1, n))()
            return b

        def get_boolean(c, vr, n, values):
            b = tmp(n)
            st = gb(c, vr, n, b, n)
            values[:n] = [int(x) for x in b[:n]]
            return st

        def set_boolean(c, vr, n, values):
            b = tmp(n)
            b[:n] = [bool(x) for x in values[:n]]
            return sb(c, vr, n, b, n)

        def c_loop(fn, name):      # the cl3_* function of execution/cloop.c doing it in C
            fn.cl3 = name
            return fn

        self._functions = {
            "fmi2GetReal": c_loop(lambda c, vr, n, v: g64(c, vr, n, v, n), "cl3_get_float64"),
            "fmi2SetReal": c_loop(lambda c, vr, n, v: s64(c, vr, n, v, n), "cl3_set_float64"),
            "fmi2GetInteger": c_loop(lambda c, vr, n, v: g32(c, vr, n, v, n), "cl3_get_int32"),
            "fmi2SetInteger": c_loop(lambda c, vr, n, v: s32(c, vr, n, v, n), "cl3_set_int32"),
            "fmi2GetBoolean": c_loop(get_boolean, "cl3_get_boolean"),
            "fmi2SetBoolean": c_loop(set_boolean, "cl3_set_boolean"),
            "fmi2GetRealOutputDerivatives": c_loop(
                lambda c, vr, n, order, v: gd(c, vr, n, order, v, n), "cl3_get_output_derivatives"),
            "fmi2DoStep": c_loop(lambda c, t, h, no_set: ds(c, t, h, True, *refs), "cl3_do_step"),
        }
        #: the FMI 3.0 C functions behind them (execution.cloop's cl_fmi3 record)
        self.fmi3_functions = {"get_float64": g64, "set_float64": s64, "get_int32": g32,
                               "set_int32": s32, "get_boolean": gb, "set_boolean": sb,
                               "get_output_derivatives": gd, "do_step": ds}

    # life cycle ----------------------------------------------------------------------------
    def setupExperiment(self, tolerance=None, startTime=0.0, stopTime=None):
        self._tolerance = tolerance
        self._times = (startTime, stopTime)

    def enterInitializationMode(self):
        start, stop = self._times
        self.fmu3.enterInitializationMode(tolerance=getattr(self, "_tolerance", None),
                                          startTime=start, stopTime=stop)

    def exitInitializationMode(self):
        self.fmu3.exitInitializationMode()

    def doStep(self, currentCommunicationPoint, communicationStepSize,
               noSetFMUStatePriorToCurrentPoint=True):
        self.fmu3.doStep(currentCommunicationPoint, communicationStepSize,
                         noSetFMUStatePriorToCurrentPoint)
        return 0

    def terminate(self):
        self.fmu3.terminate()

    def reset(self):
        self.fmu3.reset()

    def freeInstance(self):
        self.fmu3.freeInstance()

    # values --------------------------------------------------------------------------------
    def getReal(self, vr):
        return self.fmu3.getFloat64(vr)

    def setReal(self, vr, values):
        self.fmu3.setFloat64(vr, values)

    def getInteger(self, vr):
        return self.fmu3.getInt32(vr)

    def setInteger(self, vr, values):
        self.fmu3.setInt32(vr, values)

    def getBoolean(self, vr):
        return self.fmu3.getBoolean(vr)

    def setBoolean(self, vr, values):
        self.fmu3.setBoolean(vr, values)

    def getString(self, vr):
        """bytes, as FMU2Slave.getString (fmpy's FMU3Slave decodes)."""
        return [x.encode("utf-8") if isinstance(x, str) else x for x in self.fmu3.getString(vr)]

    def setString(self, vr, values):
        self.fmu3.setString(vr, values)

    # FMU state -----------------------------------------------------------------------------
    def getFMUstate(self):
        return self.fmu3.getFMUState()

    def setFMUstate(self, state):
        self.fmu3.setFMUState(state)

    def freeFMUstate(self, state):
        self.fmu3.freeFMUState(state)

    def serializeFMUstate(self, state):
        return self.fmu3.serializeFMUState(state)

    def deSerializeFMUstate(self, serializedState, state=None):
        return self.fmu3.deserializeFMUState(serializedState, state)


#: the master's names of its calls (FMI 2.0) -> the FMI 3.0 call an FMU3Slave makes
FMI3_CALLS = {"fmi2GetReal": "fmi3GetFloat64", "fmi2SetReal": "fmi3SetFloat64",
              "fmi2GetInteger": "fmi3GetInt32", "fmi2SetInteger": "fmi3SetInt32",
              "fmi2GetRealOutputDerivatives": "fmi3GetOutputDerivatives"}


def call_name(fmu, func: str) -> str:
    """``func`` (the master's name of a call, e.g. ``fmi2DoStep``, ``fmi2Get* (recording)``) as
    the call the instance ``fmu`` made: the FMI 3.0 name for an :class:`FMU3Slave`."""
    if getattr(fmu, "fmi_version", 2) != 3 or not func.startswith("fmi2"):
        return func
    head, sep, rest = func.partition(" ")
    return FMI3_CALLS.get(head, "fmi3" + head[4:]) + sep + rest


def slave_class(fmi_version: str):
    """The slave class of an FMU of ``fmi_version`` (``"2.0"`` or ``"3.0"``)."""
    return FMU3Slave if str(fmi_version).startswith("3") else FMU2Slave
