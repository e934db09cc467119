"""pppauv-cosim: FMI co-simulation of prescribed-performance formation control of AUVs
(Li et al., J. Mar. Sci. Eng. 2023, 11, 897).

Installed import name ``pppauv_cosim`` (source folder ``orchestrator/``; the FMU sources and their
math, ``fmu_src/``, are the subpackage ``pppauv_cosim.fmu_src``). Subpackages, by phase
(docs/ARCHITECTURE.md):

* :mod:`.setup` -- scenario files, ``--set``, formation expansion, SSP reading, the checked system
  structure, feasibility checks;
* :mod:`.execution` -- the master, its algorithms, the compiled loop, the worker supervisor;
* :mod:`.results` -- recording, metrics, plots;
* :mod:`.campaigns` -- Monte Carlo and parameter studies on Dask;
* :mod:`.interop` -- SSP export, fmi-cross-check;
* :mod:`.fmus` -- building and locating the built-in FMUs.

The public API (:mod:`.api`) is importable from here: ``run_scenario``, ``load_scenario``,
``setup``, ``RunResult``, ``export_ssp``, ``read_ssp``, ``run_campaign``, ``ScenarioError``.
(``setup`` is the setup-phase subpackage, callable as the API function ``setup(source, overrides)``.)
"""
__version__ = "0.2.0"

import importlib as _importlib
import importlib.util as _ilu
import sys as _sys
from pathlib import Path as _Path

_API = ("run_scenario", "run_system", "RunResult", "load_scenario", "export_ssp",
        "read_ssp", "run_campaign", "ScenarioError", "RunFailure")


def _alias_fmu_src() -> None:
    """In a source checkout ``fmu_src/`` sits beside ``orchestrator/``, not inside it (the wheel puts
    it at ``pppauv_cosim/fmu_src``): register it as the subpackage ``pppauv_cosim.fmu_src`` so one
    import path works in both."""
    name = f"{__name__}.fmu_src"
    here = _Path(__file__).resolve().parent
    if name in _sys.modules or (here / "fmu_src" / "__init__.py").is_file():
        return
    src = here.parent / "fmu_src"
    if not (src / "__init__.py").is_file():
        return
    spec = _ilu.spec_from_file_location(name, src / "__init__.py",
                                        submodule_search_locations=[str(src)])
    mod = _ilu.module_from_spec(spec)
    _sys.modules[name] = mod
    spec.loader.exec_module(mod)


_alias_fmu_src()

# ``setup`` is both the setup-phase subpackage and the API function ``setup(source, overrides)``:
# the subpackage is callable (see setup/__init__.py), imported here so the name means one thing.
from . import setup  # noqa: E402,F401


def __getattr__(name):  # lazy: `import pppauv_cosim.fmus.build` stays light
    if name in _API:
        return getattr(_importlib.import_module(f"{__name__}.api"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_API))
