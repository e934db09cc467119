"""Setup phase: from a scenario file to a checked system structure (libcosim's ``system_structure``).

* :mod:`.scenario` -- TOML reading, ``--set`` overrides, the schema, defaults, formation expansion
  into vehicles, :class:`~.scenario.Scenario` (plain data, no FMU opened);
* :mod:`.ssp` -- ``.ssp``/``.ssd`` packages read into the same scenario dict form;
* :mod:`.system` -- :func:`~.system.build_system`: FMUs read, variables, causalities, units and
  connections checked, the instance order; every problem one :class:`ScenarioError` line;
* :mod:`.feasibility` -- SPEC §9 checks of the controller parameters (registered on the system);
* :mod:`.archives` -- safe checking and extraction of FMU and SSP zips, private caches;
  :mod:`.bounds` -- size and nesting bounds of scenario input (both issue 13).

May import: errors, defaults, limits, fmus (to resolve ``builtin:`` FMUs), fmu_src.pppmath (feasibility);
never execution, results, campaigns or interop.
"""
