"""Exceptions and exit codes of pppauv-cosim.

* :class:`ScenarioError` -- anything wrong with the scenario or the FMUs it names, found before the
  first step. Its ``str()`` is ONE line ``<file>: <key>: <what is wrong>; <what to do>``; the CLI
  prints it and exits with :data:`EXIT_SETUP` (2), without a traceback.
* :class:`RunFailure` -- the run stopped during execution (FMI error/discard status, a Python
  exception, a non-finite output, an interruption). Carries instance, variable and time; the
  results recorded so far are on disk. CLI exit :data:`EXIT_FAILED` (1) or
  :data:`EXIT_INTERRUPTED` (130).
"""
from __future__ import annotations

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_SETUP = 2
EXIT_INTERRUPTED = 130


class CosimError(Exception):
    """Base class of the errors pppauv-cosim raises on purpose."""


class ScenarioError(CosimError):
    """A setup problem: one line naming the file, the key and the fix.

    ``file``: the scenario file as the user named it (or ``<dict>`` / ``--set ...``);
    ``key``: dotted key of the offending entry (``connections[3].to``), may be ``None``;
    ``message``: what is wrong; ``hint``: what to do (optional).
    """

    exit_code = EXIT_SETUP

    def __init__(self, message: str, *, file: str | None = None, key: str | None = None,
                 hint: str | None = None):
        self.message = " ".join(str(message).split())  # guarantee a single line
        self.file = file
        self.key = key
        self.hint = " ".join(str(hint).split()) if hint else None
        super().__init__(str(self))

    def __str__(self) -> str:
        parts = [p for p in (self.file, self.key) if p]
        head = ": ".join(parts)
        text = f"{head}: {self.message}" if head else self.message
        if self.hint:
            text += f"; {self.hint}"
        return text


#: how a run failed (``RunFailure.kind``, ``status.json`` ``kind``)
FAILURE_KINDS = {
    "fmi_status": "an FMI call returned Discard, Error or Fatal",
    "non_finite": "a connected or recorded output was NaN or infinite",
    "exception": "a Python exception in the master or the FMU loader",
    "timeout": "simulation.timeout (wall seconds of the whole run) was exceeded",
    "step_timeout": "simulation.step_timeout (wall seconds of one macro step or setup call) was "
                    "exceeded",
    "interrupted": "Ctrl-C / SIGTERM",
    "worker_died": "the worker process running the FMUs ended by a signal or an exit of its own",
}


class RunFailure(CosimError):
    """The run stopped early. ``status`` is ``"failed"`` or ``"interrupted"``.

    ``kind``: one of :data:`FAILURE_KINDS`; ``phase``: what the master was doing
    (``instantiate``, ``initialization``, ``run``, ...); ``model``: the FMU model name of
    ``instance``; ``how``: details of the kind (``{"signal": "SIGSEGV"}``, ``{"exit_code": 3}``,
    ``{"limit_s": 1.0}``, ``{"fmi_status": "Error", "call": "fmi2DoStep"}``)."""

    def __init__(self, message: str, *, status: str = "failed", instance: str | None = None,
                 variable: str | None = None, time: float | None = None,
                 value: float | None = None, fmi_status: int | None = None,
                 log: list[str] | None = None, kind: str | None = None,
                 phase: str | None = None, model: str | None = None, how: dict | None = None,
                 step: int | None = None):
        self.message = " ".join(str(message).split())   # one line
        self.status = status
        self.instance = instance
        self.variable = variable
        self.time = time
        self.value = value
        self.fmi_status = fmi_status
        self.log = list(log or [])
        self.kind = kind or ("interrupted" if status == "interrupted" else None)
        self.phase = phase
        self.model = model
        self.how = dict(how or {})
        self.step = step
        super().__init__(self.message)

    @property
    def exit_code(self) -> int:
        return EXIT_INTERRUPTED if self.status == "interrupted" else EXIT_FAILED


def did_you_mean(word: str, candidates, n: int = 1, cutoff: float = 0.6) -> str:
    """`` did you mean 'x'?`` (with the leading '; ') or '' -- difflib based."""
    import difflib

    cands = [str(c) for c in candidates]
    matches = difflib.get_close_matches(str(word), cands, n=max(n, 3), cutoff=cutoff)
    if len(matches) > 1:   # equally close candidates are all named ('stp': 'stop' or 'step')
        score = {m: difflib.SequenceMatcher(None, str(word), m).ratio() for m in matches}
        best = score[matches[0]]
        ties = [m for m in matches if score[m] >= best - 1e-12]
        if len(ties) > 1:      # fewest edits (a swap of neighbours is one) breaks the tie
            dist = {m: _edits(str(word).lower(), m.lower()) for m in ties}
            ties = [m for m in ties if dist[m] == min(dist.values())]
        matches = ties if len(ties) > 1 else ties[:1] if ties else matches[:n]
    if not matches:
        lower = {c.lower(): c for c in cands}
        if str(word).lower() in lower:
            matches = [lower[str(word).lower()]]
    if not matches:
        return ""
    if len(matches) == 1:
        return f"did you mean '{matches[0]}'?"
    return "did you mean " + " or ".join(f"'{m}'" for m in matches) + "?"


def _edits(a: str, b: str) -> int:
    """Optimal-string-alignment distance (insert, delete, substitute, swap neighbours)."""
    d = [[0] * (len(b) + 1) for _ in range(len(a) + 1)]
    for i in range(len(a) + 1):
        d[i][0] = i
    for j in range(len(b) + 1):
        d[0][j] = j
    for i in range(1, len(a) + 1):
        for j in range(1, len(b) + 1):
            cost = a[i - 1] != b[j - 1]
            d[i][j] = min(d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + cost)
            if i > 1 and j > 1 and a[i - 1] == b[j - 2] and a[i - 2] == b[j - 1]:
                d[i][j] = min(d[i][j], d[i - 2][j - 2] + 1)
    return d[len(a)][len(b)]
