"""The Python API of pppauv-cosim: what ``import pppauv_cosim`` exports (the CLI is a thin layer
over these functions).

* :func:`load_scenario` (setup.scenario) -- a TOML path or dict (+ overrides) -> checked
  :class:`~pppauv_cosim.setup.scenario.Scenario` data (no FMU opened);
* :func:`setup` (execution.run) -- load + build the checked system structure (FMUs read, every
  setup check done, nothing instantiated);
* :func:`run_scenario` (execution.run) -- load, check, run, record, metrics and plots; returns a
  :class:`RunResult` (never raises for run failures: see ``RunResult.status``);
* :func:`export_ssp` / :func:`read_ssp` (interop.export_ssp, setup.ssp) -- a scenario as an SSP 1.0
  package and back into the scenario dict form;
* :func:`run_campaign` (campaigns.engine) -- a ``[sweep]`` campaign on Dask;
* :class:`ScenarioError`, :class:`RunFailure` (errors).

May import: every subpackage (it is the top of the dependency graph, beside the CLI).
"""
from __future__ import annotations

from .errors import RunFailure, ScenarioError
from .execution.result import RunResult
from . import setup  # noqa: F401  (the callable setup subpackage: setup(source, overrides))
from .execution.run import run_scenario, run_system
from .setup.scenario import load_scenario


def export_ssp(source, out, overrides=None, **kw) -> dict:
    """Write the SSP 1.0 package of a scenario; see :func:`pppauv_cosim.interop.export_ssp.export_ssp`."""
    from .interop.export_ssp import export_ssp as _export

    return _export(source, out, overrides, **kw)


def read_ssp(path, parameter_set: str | None = None) -> dict:
    """Read an ``.ssp``/``.ssd`` into the scenario dict form that :func:`run_scenario` and
    :func:`load_scenario` accept (every setup check then applies)."""
    from .setup.ssp import scenario_dict_from_ssp

    return scenario_dict_from_ssp(path, parameter_set)


def run_campaign(scenario, overrides=(), **kw):
    """Run (or resume) a Monte Carlo / parameter campaign; see
    :func:`pppauv_cosim.campaigns.engine.run_campaign`."""
    from .campaigns.engine import run_campaign as _run

    return _run(scenario, overrides, **kw)


__all__ = ["load_scenario", "setup", "run_scenario", "run_system", "RunResult", "export_ssp",
           "read_ssp", "run_campaign", "ScenarioError", "RunFailure"]
