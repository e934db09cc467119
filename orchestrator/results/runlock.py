"""The exclusive lock of a run folder (issue 13 item 3): a run folder belongs to one run.

``.pppauv-run.lock`` in the folder, an OS lock (``filelock``: ``flock`` on POSIX) taken by
:func:`claim` when the folder is made (:func:`pppauv_cosim.results.recording.make_run_dir`) and
held for the run's lifetime (a forked worker inherits it: it stays held until the worker has
ended too); the lock file holds the holder's pid. A
second run with the same ``--out``, or an ``--overwrite`` of a folder in use, is refused with a
setup error naming that pid. The lock file stays (hidden) after the run; the OS releases the
lock when the holding process ends, however it ends.

The marker ``.pppauv-run`` (:func:`write_marker`) says a folder is a run folder this tool made
(one line with a format tag); only such a folder may be emptied by ``--overwrite``.

May import: errors; filelock.
"""
from __future__ import annotations

import os
from pathlib import Path

from ..errors import ScenarioError

LOCK_NAME = ".pppauv-run.lock"
MARKER_NAME = ".pppauv-run"
MARKER_FORMAT = 1
MARKER_TEXT = f"pppauv-cosim run folder, format {MARKER_FORMAT}\n"
_HELD: dict = {}      # resolved folder -> FileLock


def _key(path) -> str:
    return str(Path(path).resolve())


def holder_pid(path) -> int | None:
    """The pid written into the folder's lock file (the run holding it, or the last one)."""
    try:
        text = (Path(path) / LOCK_NAME).read_text(encoding="ascii", errors="replace").strip()
        return int(text.split()[0]) if text else None
    except (OSError, ValueError, IndexError):
        return None


_DUPS: dict = {}      # resolved folder -> our duplicate of the lock's descriptor


def _on_acquired(key):
    """Write the pid; keep a duplicate of the descriptor. filelock closes its own descriptors in
    a forked child; the duplicate (the same open file description, so the same flock) is
    inherited by the worker, which then keeps the folder locked if the supervisor dies first."""
    def cb(fd: int) -> None:
        try:
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        except OSError:       # a full disk: the lock holds all the same, the pid is unknown
            pass
        _DUPS[key] = os.dup(fd)
    return cb


def claim(path, label: str = "--out"):
    """Take the exclusive lock of the run folder ``path`` (it must exist); a
    :class:`ScenarioError` naming the holder's pid if another run holds it."""
    from filelock import FileLock, Timeout

    key = _key(path)
    if key in _HELD:
        raise ScenarioError(f"'{path}' is in use by another run of this process "
                            f"(pid {os.getpid()})", file=label,
                            hint="pick another folder")
    lock = FileLock(str(Path(path) / LOCK_NAME), timeout=0, thread_local=False,
                    preserve_lock_file=True, on_acquired=_on_acquired(key))
    try:
        lock.acquire(timeout=0)
    except Timeout:
        pid = holder_pid(path)
        raise ScenarioError(f"'{path}' is in use by a running run (pid "
                            f"{pid if pid is not None else 'unknown'})", file=label,
                            hint="wait until it ends, or pick another folder") from None
    _HELD[key] = lock
    return lock


def release(path) -> None:
    fd = _DUPS.pop(_key(path), None)
    if fd is not None:
        try:
            os.close(fd)
        except OSError:
            pass
    lock = _HELD.pop(_key(path), None)
    if lock is not None:
        try:
            lock.release(force=True)
        except Exception:
            pass


def held() -> list:
    """The run folders this process holds now."""
    return [Path(k) for k in _HELD]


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
