"""Execution: what a run returns -- :class:`RunResult` and the failure fields of ``status.json``.

May import: errors, setup.system (types only).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..errors import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, RunFailure
from ..setup.system import System


@dataclass
class RunResult:
    """What :func:`~pppauv_cosim.run_scenario` returns.

    ``status``: ``ok`` | ``failed`` | ``interrupted`` (``failure`` says which block, call and time);
    ``run_dir``: the run folder (timeseries.csv, status.json, metadata.json, metrics.*, plots/);
    ``series``: ``{'time': ndarray, 'inst.var': ndarray}`` at the recording interval (SI units of
    the FMU variables); :meth:`to_numpy` / :meth:`to_dataframe` give the same as one table;
    ``wall_time`` [s]; ``steps_done``: macro steps taken; ``warnings``: setup/run warnings.
    """
    status: str                      # ok | failed | interrupted
    run_dir: Path | None
    series: dict                     # {'time': ndarray, 'inst.var': ndarray} (decimated)
    system: System
    wall_time: float
    message: str = ""
    failure: RunFailure | None = None
    steps_done: int = 0
    warnings: list = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        if self.status == "ok":
            return EXIT_OK
        return EXIT_INTERRUPTED if self.status == "interrupted" else EXIT_FAILED

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def columns(self) -> list:
        """The recorded signal names, ``time`` first (``inst.var``)."""
        names = list(self.series)
        return (["time"] if "time" in names else []) + [n for n in names if n != "time"]

    def to_numpy(self):
        """The time series as a numpy structured array (one field per column, float64)."""
        import numpy as np

        cols = self.columns()
        n = len(self.series[cols[0]]) if cols else 0
        out = np.empty(n, dtype=[(c, "f8") for c in cols])
        for c in cols:
            out[c] = self.series[c]
        return out

    def to_dataframe(self):
        """The time series as a pandas DataFrame indexed by ``time`` (needs pandas installed)."""
        try:
            import pandas as pd
        except ImportError as exc:
            raise ImportError("RunResult.to_dataframe needs pandas (pip install pandas); "
                              "RunResult.to_numpy gives a numpy structured array") from exc
        cols = self.columns()
        df = pd.DataFrame({c: self.series[c] for c in cols})
        return df.set_index("time") if "time" in cols else df


def failure_fields(failure: RunFailure | None) -> dict:
    """The status.json fields describing a failure (all None for a successful run)."""
    f = failure
    return {"instance": f.instance if f else None,
            "model": f.model if f else None,
            "variable": f.variable if f else None,
            "value": repr(f.value) if f and f.value is not None else None,
            "fmi_status": f.fmi_status if f else None,
            "kind": f.kind if f else None,
            "phase": f.phase if f else None,
            "how": dict(f.how) if f else None,
            "step": f.step if f else None,
            "log": list(f.log) if f else []}
