"""Setup phase: from a scenario file to a checked system structure (libcosim's ``system_structure``).

* :mod:`.scenario` -- TOML reading, ``--set`` overrides, the schema, defaults, formation expansion
  into vehicles, :class:`~.scenario.Scenario` (plain data, no FMU opened);
* :mod:`.schema` -- the JSON Schema of a scenario file, generated from :mod:`.scenario`'s key
  tables (``pppauv-cosim schema``);
* :mod:`.ssp` -- ``.ssp``/``.ssd`` packages read into the same scenario dict form;
* :mod:`.system` -- :func:`~.system.build_system`: FMUs read, variables, causalities, units and
  connections checked, the instance order; every problem one :class:`ScenarioError` line;
* :mod:`.feasibility` -- SPEC §9 checks of the controller parameters (registered on the system);
* :mod:`.archives` -- safe checking and extraction of FMU and SSP zips, private caches;
  :mod:`.bounds` -- size and nesting bounds of scenario input (both issue 13).

May import: errors, defaults, limits, scratch, fmus (to resolve ``builtin:`` FMUs), fmu_src.pppmath (feasibility);
never execution, results, campaigns or interop.
"""
import sys as _sys
import types as _types


class _CallableSetup(_types.ModuleType):
    """``pppauv_cosim.setup`` is this subpackage *and* the API function ``setup(source,
    overrides=None, log=None)``: calling the package loads and checks a scenario (no FMU is
    instantiated) and returns the checked :class:`~pppauv_cosim.setup.system.System`."""

    def __call__(self, source, overrides=None, log=None):
        from .scenario import Scenario, load_scenario
        from .system import build_system

        sc = source if isinstance(source, Scenario) else load_scenario(source, overrides)
        return build_system(sc, log=log)


_sys.modules[__name__].__class__ = _CallableSetup
