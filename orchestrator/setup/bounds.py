"""Bounds on scenario input (issue 13 item 5): a scenario file must be a regular file within
``MAX_SCENARIO_BYTES`` (``/dev/zero`` or a multi-GB file is refused before it is read), tables and
arrays nest at most ``MAX_TOML_DEPTH`` levels (file, dict or ``--set``; deeper TOML made the
parser recurse until RecursionError), one ``--set`` is at most ``MAX_SET_LENGTH`` characters.
Each error names the limit and its environment variable (:mod:`pppauv_cosim.limits`).

May import: errors, limits."""
from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path

from .. import limits
from ..errors import ScenarioError


def read_scenario_file(path: Path, label: str) -> bytes:
    """The bytes of a scenario file: a regular file, at most ``MAX_SCENARIO_BYTES`` (the size is
    checked before and while reading: a file that grows is cut at the limit and refused).
    OSErrors propagate (the caller names them)."""
    st = os.stat(path)
    if stat.S_ISDIR(st.st_mode):
        raise IsADirectoryError(str(path))
    if not stat.S_ISREG(st.st_mode):
        raise ScenarioError("is not a regular file (a device, FIFO or socket)", file=label,
                            hint="give the path of a .toml file")
    cap = limits.get("MAX_SCENARIO_BYTES")
    if cap and st.st_size > cap:
        raise ScenarioError(f"is {st.st_size} bytes ({limits.describe('MAX_SCENARIO_BYTES')})",
                            file=label, hint="is it really a scenario file?")
    with open(path, "rb") as fh:
        data = fh.read(cap + 1) if cap else fh.read()
    if cap and len(data) > cap:
        raise ScenarioError(f"is more than {cap} bytes ({limits.describe('MAX_SCENARIO_BYTES')})",
                            file=label, hint="is it really a scenario file?")
    return data


def _too_deep(label, key=None) -> ScenarioError:
    if not limits.get("MAX_TOML_DEPTH"):     # no limit of ours: the TOML reader's recursion
        return ScenarioError("tables/arrays nested too deeply for the TOML reader (Python's "
                             "recursion limit; MAX_TOML_DEPTH = 0 sets no limit of its own)",
                             file=label, key=key, hint="flatten the structure")
    return ScenarioError(f"tables/arrays nested more than {limits.get('MAX_TOML_DEPTH')} levels "
                         f"deep ({limits.describe('MAX_TOML_DEPTH')})", file=label, key=key,
                         hint="flatten the structure")


def loads(text: str, label: str, key=None) -> dict:
    """``tomllib.loads`` with the nesting bounded (TOMLDecodeError propagates)."""
    try:
        data = tomllib.loads(text)
    except RecursionError:
        raise _too_deep(label, key) from None
    check_depth(data, label, key)
    return data


def check_depth(data, label: str, key=None) -> None:
    lim = limits.get("MAX_TOML_DEPTH")
    if lim and limits.depth(data, lim) > lim:
        raise _too_deep(label, key)


def check_override(text: str) -> None:
    """One ``--set KEY=VALUE``: length and the number of key parts."""
    cap = limits.get("MAX_SET_LENGTH")
    if cap and len(text) > cap:
        raise ScenarioError(f"'{text[:40]}...' is {len(text)} characters "
                            f"({limits.describe('MAX_SET_LENGTH')})", file="--set",
                            hint="put large values into the scenario file")
    key = text.partition("=")[0]
    lim = limits.get("MAX_TOML_DEPTH")
    if lim and key.count(".") + 1 > lim:
        raise _too_deep("--set", key[:60] + ("..." if len(key) > 60 else ""))
