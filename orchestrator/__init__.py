"""pppauv-cosim orchestrator: scenario loading, setup checks, master algorithm, results."""
__version__ = "0.1.0"

_API = {"run_scenario": "master", "RunResult": "master", "setup": "master",
        "load_scenario": "scenario", "build_system": "system", "ScenarioError": "errors",
        "RunFailure": "errors", "add_feasibility_check": "system"}


def __getattr__(name):  # lazy: `import orchestrator.build` stays light
    if name in _API:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_API[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
