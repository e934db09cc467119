"""Cheap stale checks: a value computed from files, remembered by the files' stat signatures
(issue 10 item 5).

Every run checks that the built-in FMUs are up to date: a SHA-256 over all their sources
(:func:`pppauv_cosim.fmus.native_build.source_hash`, :func:`pppauv_cosim.fmus.build.source_hash`).
Hashing them, importing pythonfmu for its version and asking each compiler for its target
(``cc -dumpmachine``) on every run is a fixed cost of ~20-30 ms. :func:`remembered` computes such a
value once and stores it with a *stamp* -- path, size, mtime_ns, ctime_ns and inode of every input
file -- and returns the stored value while every input's stamp is unchanged; a file that was
edited, replaced, added to or removed from the input list (the caller lists the inputs anew on every
call, globs included) makes it compute the value again.

Correctness rules (as git's index):

* a stamp is not stored while any input was modified less than :data:`RACY_NS` (2 s) before: on a
  file system with coarse time stamps an edit in the same tick that keeps the size would not show;
  such a file is hashed on every call until it is older;
* ctime_ns and the inode are part of the stamp: ``cp -p``, ``tar`` or ``rsync -a`` can restore an
  old mtime, never the ctime of the new inode;
* the caller's ``extra`` string (everything the value depends on besides the files' contents) must
  match too;
* anything unreadable (no cache folder, a corrupt or concurrent half-written stamp file) just
  means computing the value: a stamp never replaces the check, it only skips repeating it.

Stamps live in the user cache folder, ``<user cache>/pppauv-cosim/stamps/`` (as the build locks:
the build folder holds nothing but FMUs), one small JSON file per (kind, key), written atomically;
``$PPPAUV_STAMP_DIR`` overrides the folder.

May import: the standard library, platformdirs.
"""
from __future__ import annotations

import hashlib
import json
import os
import threading
import time
from pathlib import Path

#: inputs modified less than this before now are not stamped (coarse file-system clocks)
RACY_NS = 2_000_000_000
_FORMAT = 1


def stamp_dir() -> Path:
    """``$PPPAUV_STAMP_DIR``, else ``platformdirs.user_cache_dir("pppauv-cosim")/stamps``."""
    env = os.environ.get("PPPAUV_STAMP_DIR")
    if env:
        return Path(env)
    from platformdirs import user_cache_dir

    return Path(user_cache_dir("pppauv-cosim")) / "stamps"


def signature(files) -> list:
    """``[[path, size, mtime_ns, ctime_ns, inode], ...]`` of ``files`` (None fields: missing).
    A folder is stamped too: its mtime changes when an entry is added, removed or renamed."""
    out = []
    for f in files:
        p = os.fspath(f)
        try:
            st = os.stat(p)
        except OSError:
            out.append([p, None, None, None, None])
            continue
        out.append([p, st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino])
    return out


def _path(kind: str, key: str) -> Path:
    return stamp_dir() / f"{kind}-{hashlib.sha256(key.encode()).hexdigest()[:20]}.json"


def _load(path: Path):
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


def _store(path: Path, record: dict) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(record, fh)
        os.replace(tmp, path)
    except OSError:
        pass


def _stampable(sig) -> bool:
    """No input changed in the last :data:`RACY_NS` (a missing input is stamped as missing: one
    that appears changes the signature)."""
    limit = time.time_ns() - RACY_NS
    return all(s[1] is None or (s[2] < limit and s[3] < limit) for s in sig)


def remembered(kind: str, key: str, files, compute, extra: str = ""):
    """``compute()`` -- or the value stored for (``kind``, ``key``) when its stamp records the
    same ``extra`` and the same :func:`signature` of ``files`` (the complete list of inputs, in a
    fixed order). The value must be JSON-serializable (a tuple comes back as a list); None is
    returned but never stored (a computation that could not tell is repeated next time)."""
    sig = signature(files)
    return remembered_by(kind, key, sig, compute, extra, stampable=_stampable(sig))


def remembered_by(kind: str, key: str, sig, compute, extra: str = "", stampable: bool = True):
    """:func:`remembered` with a signature the caller made (any JSON value that changes whenever
    an input does); ``stampable=False``: compute and do not store (racy inputs)."""
    path = _path(kind, key)
    rec = _load(path)
    if (isinstance(rec, dict) and rec.get("format") == _FORMAT and rec.get("key") == key
            and rec.get("extra") == extra and rec.get("files") == sig and "value" in rec):
        return rec["value"]
    value = compute()
    if value is not None and stampable:
        _store(path, {"format": _FORMAT, "key": key, "extra": extra, "files": sig,
                      "value": value})
    return value
