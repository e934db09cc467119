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
