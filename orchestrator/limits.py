"""Bounds on input and output sizes (issue 13): one table, each limit settable by an environment
variable (``PPPAUV_<NAME>``, an integer; ``0`` means no limit) for the user who needs more.

Every message that reports a limit names it as ``limit NAME = value (env PPPAUV_NAME)``, so the
fix is in the message. The table is printed in the README section "Limits".

::

    from pppauv_cosim import limits
    limits.get("MAX_SCENARIO_BYTES")          # the value in force (env var or default)
    limits.describe("MAX_SCENARIO_BYTES")     # "limit MAX_SCENARIO_BYTES = 16777216 (env ...)"

May import: the standard library only.
"""
from __future__ import annotations

import os

#: name -> (default, unit, what it bounds)
LIMITS: dict[str, tuple[int, str, str]] = {
    "MAX_SCENARIO_BYTES": (16 << 20, "bytes", "size of a scenario TOML file"),
    "MAX_TOML_DEPTH": (32, "levels", "nesting of tables/arrays in a scenario (file, dict or --set)"),
    "MAX_SET_LENGTH": (65536, "characters", "length of one --set KEY=VALUE"),
    "MAX_MODEL_DESCRIPTION_BYTES": (16 << 20, "bytes", "uncompressed modelDescription.xml of an FMU"),
    "MAX_ARCHIVE_MEMBERS": (20000, "members", "files and folders in an FMU or SSP archive"),
    "MAX_ARCHIVE_BYTES": (1 << 30, "bytes", "uncompressed size of an FMU or SSP archive"),
    "MAX_COMPRESSION_RATIO": (200, "x", "uncompressed/compressed size of one archive member "
                                        "(members above 1 MiB)"),
    "MAX_FMU_LOG_BYTES": (16 << 20, "bytes", "fmu_messages.log of one run (then a truncation note)"),
    "MAX_FMU_OUTPUT_BYTES": (16 << 20, "bytes", "fmu_output.log: what the FMUs write to stdout "
                                                "and stderr in a worker (then a truncation note)"),
    "MAX_MESSAGE_CHARS": (4000, "characters", "one FMU log message as kept (fmu_messages.log, "
                                              "status.json; then a note)"),
    "MAX_METADATA_BYTES": (8 << 20, "bytes", "metadata.json (bigger fields are summarized)"),
    "MAX_STATUS_BYTES": (1 << 20, "bytes", "status.json (longer fields are cut, with a note)"),
    "MAX_WARNINGS_SHOWN": (20, "lines", "setup warnings printed (then a count)"),
}

ENV_PREFIX = "PPPAUV_"


def env_name(name: str) -> str:
    return ENV_PREFIX + name


#: the largest value a limit may be set to (beyond it sizes overflow the C types they meet)
MAX_VALUE = 1 << 62


def _parse(raw: str):
    """The integer of an environment value, or None if it is not one in 0 .. MAX_VALUE."""
    text = raw.strip().replace("_", "")
    if not text.isdigit() or len(text) > 20:
        return None
    value = int(text)
    return value if value <= MAX_VALUE else None


def get(name: str) -> int:
    """The limit in force: ``$PPPAUV_<name>`` if set to an integer 0 .. MAX_VALUE, else the
    default (:func:`check_environment` refuses anything else up front). 0 = unlimited (callers
    test ``if lim and size > lim``)."""
    default = LIMITS[name][0]
    raw = os.environ.get(env_name(name))
    if raw is None or not raw.strip():
        return default
    value = _parse(raw)
    return default if value is None else value


#: other environment variables with a number: name -> what it must be
NUMBERS = {"PPPAUV_PROGRESS_SECONDS": "a number of seconds >= 0"}


def check_environment(environ=None) -> list:
    """``[(variable, one-line problem), ...]`` for every ``PPPAUV_*`` limit or number that is set
    to something it cannot be (garbage, negative, too large)."""
    import math

    env = os.environ if environ is None else environ
    out = []
    for name in LIMITS:
        raw = env.get(env_name(name))
        if raw is not None and raw.strip() and _parse(raw) is None:
            out.append((env_name(name), f"'{raw[:40]}' is not an integer from 0 (no limit) to "
                                        f"{MAX_VALUE} ({LIMITS[name][1]})"))
    for var, what in NUMBERS.items():
        raw = env.get(var)
        if raw is None or not raw.strip():
            continue
        try:
            ok = math.isfinite(float(raw)) and float(raw) >= 0
        except ValueError:
            ok = False
        if not ok:
            out.append((var, f"'{raw[:40]}' is not {what}"))
    return out


def describe(name: str) -> str:
    """``limit NAME = value unit (raise it with PPPAUV_NAME)`` for messages."""
    return (f"limit {name} = {get(name)} {LIMITS[name][1]}; raise it with the environment "
            f"variable {env_name(name)}")


def exceeded(name: str, value) -> bool:
    lim = get(name)
    return bool(lim) and value > lim


def summarize(lines, name: str = "MAX_WARNINGS_SHOWN") -> list:
    """The first ``limit`` lines, then one line counting the rest."""
    lines = list(lines)
    n = get(name)
    if not n or len(lines) <= n:
        return lines
    return lines[:n] + [f"... and {len(lines) - n} more (only the first {n} are shown: "
                        f"{describe(name)})"]


def depth(obj, limit: int) -> int:
    """Nesting depth of dicts/lists in ``obj`` (iterative: no recursion on hostile input);
    stops counting at ``limit + 1``."""
    best = 0
    stack = [(obj, 1)]
    while stack:
        o, d = stack.pop()
        if isinstance(o, dict):
            children = o.values()
        elif isinstance(o, (list, tuple)):
            children = o
        else:
            continue
        best = max(best, d)
        if limit and best > limit:
            return best
        stack.extend((c, d + 1) for c in children if isinstance(c, (dict, list, tuple)))
    return best


def table_markdown() -> str:
    """The README table of the limits."""
    rows = ["| limit | default | environment variable | bounds |", "|---|---|---|---|"]
    for name, (default, unit, what) in LIMITS.items():
        shown = f"{default >> 20} MiB" if unit == "bytes" and default >= 1 << 20 else \
            f"{default} {unit}"
        rows.append(f"| `{name}` | {shown} | `{env_name(name)}` | {what} |")
    return "\n".join(rows)


def cut(text: str, name: str = "MAX_MESSAGE_CHARS") -> str:
    """``text`` within the limit ``name`` (characters), else its start and a note."""
    n = get(name)
    if not n or len(text) <= n or " [... cut: " in text[n - 64:n + 64]:    # (cut already)
        return text
    return (f"{text[:n]} [... cut: {len(text)} characters in all; {describe(name)}]")
