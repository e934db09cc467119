"""Execution: the package versions of a run's metadata (``metadata.json`` "packages"), cheaply
(issue 10 item 5).

:func:`package_versions` gives the same content as asking ``importlib.metadata.version`` for
every package on every run, without its fixed cost (~20-30 ms: importing importlib.metadata and
scanning every ``sys.path`` folder for each package):

* a package already imported reports its own ``__version__`` (as before);
* the others' versions come from ``importlib.metadata``, remembered across runs by
  :func:`pppauv_cosim.fmus.stamps.remembered` under the stat stamps of the interpreter and of every
  ``sys.path`` folder: installing, upgrading or removing a distribution adds or removes a
  ``*.dist-info`` entry, which changes the folder's mtime, and the versions are looked up again.

May import: the standard library, fmus.stamps.
"""
from __future__ import annotations

import os
import sys

#: the distributions named in metadata.json "packages", in this order
PACKAGES = ("pppauv-cosim", "fmpy", "pythonfmu", "numpy", "scipy", "tqdm", "pyarrow",
            "matplotlib")


def _lookup(packages) -> dict:
    from importlib import metadata

    out = {}
    for pkg in packages:
        try:
            out[pkg] = metadata.version(pkg)
        except Exception:
            out[pkg] = None
    return out


def _path_entries() -> list[str]:
    return [p or os.getcwd() for p in sys.path]


def installed_versions(packages=PACKAGES) -> dict:
    """{distribution: version or None} per ``importlib.metadata.version``, remembered while the
    interpreter and the ``sys.path`` folders are unchanged."""
    from ..fmus import stamps

    entries = _path_entries()
    key = "\0".join([sys.executable, *entries])
    return stamps.remembered("versions", key, [sys.executable, *entries],
                             lambda: _lookup(packages), extra="\n".join(packages))


def package_versions(packages=PACKAGES) -> dict:
    """The "packages" of metadata.json: an imported package's ``__version__``, else the installed
    distribution's version (None: not installed)."""
    out, missing = {}, []
    for pkg in packages:
        mod = sys.modules.get(pkg)      # an imported package knows its version (no metadata scan)
        if mod is not None and isinstance(getattr(mod, "__version__", None), str):
            out[pkg] = mod.__version__
        else:
            out[pkg] = None
            missing.append(pkg)
    if missing:
        found = installed_versions(packages)
        for pkg in missing:
            out[pkg] = found.get(pkg)
    if out.get("pppauv-cosim") is None:
        from .. import __version__

        out["pppauv-cosim"] = __version__ + " (source tree)"
    return out
