"""Execution: the package versions of a run's metadata (``metadata.json`` "packages"), cheaply
(issue 10 item 5).

:func:`package_versions` gives the same content as asking ``importlib.metadata.version`` for
every package on every run, without its fixed cost (~20-30 ms: importing importlib.metadata and
scanning every ``sys.path`` folder for each package):

* a package already imported reports its own ``__version__`` (as before);
* the others' versions come from ``importlib.metadata``, remembered across runs
  (:func:`pppauv_cosim.fmus.stamps.remembered_by`) under a signature of the interpreter and of
  the distributions on ``sys.path`` (:func:`distribution_signature`: every ``*.dist-info``,
  ``*.egg-info`` and ``*.egg`` entry of every path folder, with inode and times): installing,
  upgrading or removing a distribution adds, replaces or removes one, and the versions are
  looked up again; other changes of a folder (a run folder made in the current directory) do
  not count.

May import: the standard library, fmus.stamps.
"""
from __future__ import annotations

import os
import sys
import time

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


_DIST_SUFFIXES = (".dist-info", ".egg-info", ".egg")


def distribution_signature(entries) -> tuple[list, bool]:
    """(signature, stampable) of what ``importlib.metadata`` can find on the path ``entries``:
    per entry its distribution folders and files (``*.dist-info``, ``*.egg-info``, ``*.egg``:
    name, inode, mtime_ns, ctime_ns) for a folder, its stat for a file, None if missing. Other
    entries of a folder (a run folder made in the current directory) do not count; installing,
    upgrading or removing a distribution adds, replaces or removes one of these. Not stampable
    while one of them changed in the last :data:`pppauv_cosim.fmus.stamps.RACY_NS`."""
    from ..fmus import stamps

    limit = time.time_ns() - stamps.RACY_NS
    sig, ok = [], True
    for p in entries:
        try:
            if not os.path.isdir(p):
                st = os.stat(p)
                sig.append([p, "file", st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino])
                ok = ok and st.st_mtime_ns < limit and st.st_ctime_ns < limit
                continue
            found = []
            with os.scandir(p) as it:
                for e in it:
                    if e.name.lower().endswith(_DIST_SUFFIXES):
                        try:
                            st = e.stat()
                        except OSError:       # e.g. a dangling link: not stampable
                            found.append([e.name, None])
                            ok = False
                            continue
                        found.append([e.name, st.st_ino, st.st_mtime_ns, st.st_ctime_ns])
                        ok = ok and st.st_mtime_ns < limit and st.st_ctime_ns < limit
        except FileNotFoundError:             # a missing entry (python311.zip): stays missing
            sig.append([p, None])
            continue
        except OSError:
            sig.append([p, None])
            ok = False                        # an unreadable folder: look the versions up
            continue
        sig.append([p, "dir", sorted(found)])
    return sig, ok


def installed_versions(packages=PACKAGES) -> dict:
    """{distribution: version or None} per ``importlib.metadata.version``, remembered while the
    interpreter and the distributions on ``sys.path`` are unchanged."""
    from ..fmus import stamps

    entries = _path_entries()
    sig, ok = distribution_signature(entries)
    exe = stamps.signature([sys.executable])
    # one record per interpreter (the path entries, the current directory among them, are part
    # of the signature: another folder replaces the record instead of adding one)
    return stamps.remembered_by("versions", sys.executable, exe + sig,
                                lambda: _lookup(packages), extra="\n".join(packages),
                                stampable=ok)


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
