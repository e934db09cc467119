"""Execution: fmpy's ``FMU2Slave`` without its per-instance cost of reading the FMI function
signatures (issue 10 item 5).

fmpy builds the ctypes function table of every instance from the Python signatures of its
``fmi2*`` methods (``inspect.signature`` of ~45 methods: ~1 ms per instance, 12 ms for the
3-vehicle formation's 12 instances). The table depends on the class only, not on the FMU:
:class:`FMU2Slave` lets fmpy build it once per process and class, then gives each further
instance the same argument names, argument types and result types on the C functions of its own
shared library (``getattr(dll, name)``, as fmpy does) -- the same ``_functions`` as fmpy's.
Where fmpy does not work that way (another version), it is plain fmpy.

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
