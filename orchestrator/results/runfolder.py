"""The end of a run folder's life (issue 13 item 4): it always ends with a final ``status.json``
(the exclusive lock of the folder is :mod:`pppauv_cosim.results.runlock`).

* **room for the final status** (:func:`reserve`): ``.status.reserve``, 256 KiB allocated when the
  run starts. If writing ``status.json`` fails because the disk is full (ENOSPC/EDQUOT), the
  reserve is freed and the write retried; as a last resort a short status is written over the
  old file in place. :func:`finish` removes it.
* **the marker** (:func:`write_marker`, :func:`marker_problem`): ``.pppauv-run``, one line with
  the format tag, written into every run folder when it is made. ``--overwrite`` empties only a
  folder with this marker (a regular file with a known format); anything else is refused.
* **final status on every path** (:func:`finalize`): a status still ``running`` is replaced by
  ``error`` (the exception's one-line message) or ``interrupted``; the CLI calls
  :func:`finalize_all` on its internal-error path.

May import: errors, results.recording, results.runlock.
"""
from __future__ import annotations

import errno
import os
from pathlib import Path


MARKER_NAME = ".pppauv-run"
MARKER_FORMAT = 1
MARKER_TEXT = f"pppauv-cosim run folder, format {MARKER_FORMAT}\n"
RESERVE_NAME = ".status.reserve"
RESERVE_BYTES = 256 << 10
FULL_ERRNOS = {errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC), errno.EFBIG}
FINAL = ("ok", "failed", "interrupted", "error")

def write_marker(run_dir) -> None:
    """Mark ``run_dir`` as a run folder made by this tool (see :func:`marker_problem`)."""
    p = Path(run_dir) / MARKER_NAME
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0), 0o644)
    try:
        os.write(fd, MARKER_TEXT.encode("ascii"))
    finally:
        os.close(fd)


def marker_problem(run_dir) -> str | None:
    """None if ``run_dir`` carries this tool's marker, else what is wrong with it (one phrase)."""
    import stat

    p = Path(run_dir) / MARKER_NAME
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        return f"no {MARKER_NAME} marker"
    except OSError as exc:
        return f"its {MARKER_NAME} marker cannot be read ({exc.strerror or exc})"
    if not stat.S_ISREG(st.st_mode):
        return f"its {MARKER_NAME} marker is not a regular file"
    try:
        with open(p, "rb") as fh:
            head = fh.read(200).decode("ascii", "replace")
    except OSError as exc:
        return f"its {MARKER_NAME} marker cannot be read ({exc.strerror or exc})"
    if head == MARKER_TEXT:
        return None
    first = " ".join(head.split())[:80]
    return f"its {MARKER_NAME} marker says '{first}', not '{MARKER_TEXT.strip()}'"


def is_run_folder(run_dir) -> bool:
    return marker_problem(run_dir) is None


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


def write_status(run_dir, status: dict) -> None:
    """Write ``status.json`` atomically; on a full disk free the reserve and retry, then write
    a short status in place (raises only if even that fails)."""
    from .recording import write_json_atomic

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
    short = {k: status.get(k) for k in ("status", "message", "kind", "steps_done",
                                          "steps_total", "time", "pid", "execution")}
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


def finish(run_dir) -> None:
    """The run is over: drop the reserve, release the lock."""
    from .runlock import release

    _drop_reserve(run_dir)
    release(run_dir)
