"""The end of a run folder's life (issue 13 item 4): it always ends with a final ``status.json``
(the exclusive lock of the folder is :mod:`pppauv_cosim.results.runlock`).

* **room for the final status** (:func:`reserve`): ``.status.reserve``, 256 KiB allocated when the
  run starts. If writing ``status.json`` fails because the disk is full (ENOSPC/EDQUOT), the
  reserve is freed and the write retried; as a last resort a short status is written over the
  old file in place. :func:`finish` removes it.
* **the marker** (:func:`~pppauv_cosim.results.runlock.write_marker`): ``.pppauv-run``, one line
  with the format tag, written into every run folder when it is made. ``--overwrite`` empties
  only a folder with this marker (a regular file with a known format); anything else is refused.
* **runs that died** (:func:`settle_dead`): a run folder with its reserve still there and its
  lock free belongs to a run whose processes all ended without a final status; the next run
  made in the same ``outputs.directory`` (or with that ``--out``) settles it (``interrupted``,
  the time series cut and renamed, the reserve dropped).
* **final status on every path** (:func:`finalize`): a status still ``running`` is replaced by
  ``error`` (the exception's one-line message) or ``interrupted``; the CLI calls
  :func:`finalize_all` on its internal-error path.

May import: errors, limits, results.recording, results.runlock.
"""
from __future__ import annotations

import errno
import os
from pathlib import Path

from .runlock import MARKER_NAME, is_run_folder, marker_problem, write_marker  # noqa: F401


RESERVE_NAME = ".status.reserve"
RESERVE_BYTES = 256 << 10
FULL_ERRNOS = {errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC), errno.EFBIG}
FINAL = ("ok", "failed", "interrupted", "error")

def reserve(run_dir) -> None:
    """Allocate the room for the final status (best effort)."""
    p = Path(run_dir) / RESERVE_NAME
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    except OSError:
        return
    try:
        try:
            os.posix_fallocate(fd, 0, RESERVE_BYTES)
        except (AttributeError, OSError):
            os.write(fd, b"\0" * RESERVE_BYTES)
    except OSError:
        pass
    finally:
        os.close(fd)


def _drop_reserve(run_dir) -> bool:
    try:
        os.unlink(Path(run_dir) / RESERVE_NAME)
        return True
    except OSError:
        return False


def is_disk_full(exc) -> bool:
    return isinstance(exc, OSError) and exc.errno in FULL_ERRNOS


def describe_write_error(exc: OSError, what: str) -> str:
    """One line: ``cannot write <what>: disk full (...)``."""
    why = exc.strerror or str(exc)
    if is_disk_full(exc):
        why = f"the disk is full ({why}, errno {exc.errno})"
    where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
    return " ".join(f"cannot write {what}{where}: {why}".split())


def _shrink(v, n: int):
    if isinstance(v, str) and len(v) > n:
        return f"{v[:n]} [... cut: {len(v)} characters in all]"
    if isinstance(v, (list, tuple)):
        return [_shrink(x, n) for x in list(v)[-20:]]
    if isinstance(v, dict):
        return {k: _shrink(x, n) for k, x in list(v.items())[:200]}
    return v


SHORT_FIELDS = ("status", "message", "kind", "instance", "model", "variable", "time", "phase",
                "step", "steps_done", "steps_total", "rows", "timeseries", "pid", "execution")


def bounded_status(status: dict) -> dict:
    """``status`` within ``MAX_STATUS_BYTES`` (:mod:`pppauv_cosim.limits`): if it is bigger,
    every long text is cut (to 4000, then 500, then 100 characters; lists to their last 20
    items) and ``truncated`` names the limit; at last only the short fields are kept."""
    import json

    from .. import limits

    cap = limits.get("MAX_STATUS_BYTES")

    def size(d):
        return len(json.dumps(d, default=str, indent=2))

    if not cap or size(status) <= cap:
        return status
    note = limits.describe("MAX_STATUS_BYTES")
    for n in (4000, 500, 100):
        st = {k: _shrink(v, n) for k, v in status.items()}
        st["truncated"] = note
        if size(st) <= cap:
            return st
    st = {k: _shrink(status.get(k), 100) for k in SHORT_FIELDS}
    st["truncated"] = note
    return st


def write_status(run_dir, status: dict) -> None:
    """Write ``status.json`` atomically, within ``MAX_STATUS_BYTES`` (:func:`bounded_status`);
    on a full disk free the reserve and retry, then write a short status in place (raises only
    if even that fails)."""
    from .recording import write_json_atomic

    status = bounded_status(status)
    path = Path(run_dir) / "status.json"
    try:
        write_json_atomic(path, status)
        return
    except OSError as exc:
        first = exc
    _drop_reserve(run_dir)
    if is_disk_full(first):
        status = dict(status, disk_full=True)
    try:
        write_json_atomic(path, status)
        return
    except OSError:
        pass
    short = {k: status.get(k) for k in SHORT_FIELDS}
    short["message"] = str(short.get("message") or "")[:500]
    short["disk_full"] = is_disk_full(first)
    import json

    text = (json.dumps(short, default=str) + "\n").encode("utf-8")
    with open(path, "r+b" if path.exists() else "wb") as fh:
        fh.truncate(0)
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def current_status(run_dir) -> dict | None:
    from .recording import read_json

    try:
        return read_json(Path(run_dir) / "status.json")
    except Exception:
        return None


def finalize(run_dir, status: str, message: str, **fields) -> bool:
    """If ``status.json`` is missing or still ``running``: write a final one (``status`` =
    error | interrupted | failed, ``message`` one line, the running status's fields kept).
    Returns whether it wrote one."""
    cur = current_status(run_dir)
    if cur is not None and cur.get("status") in FINAL:
        return False
    base = dict(cur or {})
    base.update({"status": status, "message": " ".join(str(message).split())[:2000]}, **fields)
    base.setdefault("kind", "error" if status == "error" else status)
    try:
        write_status(run_dir, base)
    except OSError:
        return False
    return True


def finalize_all(status: str, message: str, **fields) -> list:
    """:func:`finalize` every run folder this process holds (the CLI's last resort)."""
    from .runlock import held

    done = []
    for d in held():
        if finalize(d, status, message, **fields):
            done.append(d)
    return done


def settle(run_dir) -> bool:
    """A run folder whose processes all ended without a final status (kill -9 of every
    process, a power loss): its time series cut after the last complete row and renamed,
    ``status.json`` ``interrupted``, the reserve dropped. The caller holds the folder's lock
    (so no run is using it). Returns whether it changed anything."""
    from .recording import CSV_NAME, recover_partial

    cur = current_status(run_dir)
    if cur is not None and cur.get("status") in FINAL:
        return _drop_reserve(run_dir)
    try:
        path, rows = recover_partial(run_dir)
    except OSError:
        path, rows = None, 0
    finalize(run_dir, "interrupted",
             "interrupted: the run's processes ended without writing a final status (killed "
             f"by SIGKILL, or the machine stopped); {rows} complete rows kept",
             kind="interrupted", how={"settled_by": os.getpid()}, rows=rows,
             timeseries=CSV_NAME if path is not None else None)
    _drop_reserve(run_dir)
    return True


def settle_if_dead(d) -> bool:
    """:func:`settle` the run folder ``d`` if it still has its reserve (a run going on, or one
    that died) and its lock is free (it died)."""
    from ..errors import ScenarioError
    from .runlock import claim, release

    d = Path(d)
    try:
        if d.is_symlink() or not d.is_dir() or not (d / RESERVE_NAME).exists() \
                or not is_run_folder(d):
            return False
        claim(d)
    except (OSError, ScenarioError):
        return False             # in use by a live run, or unreadable
    try:
        return settle(d)
    except OSError:
        return False
    finally:
        release(d)


def settle_dead(base, limit: int = 10000) -> list:
    """:func:`settle_if_dead` every folder directly under ``base``. Returns the settled ones."""
    try:
        entries = [Path(e.path) for e in list(os.scandir(base))[:limit]]
    except OSError:
        return []
    return [d for d in entries if settle_if_dead(d)]


def finish(run_dir) -> None:
    """The run is over: drop the reserve, release the lock."""
    from .runlock import release

    _drop_reserve(run_dir)
    release(run_dir)
