"""Execution: ending every process a run started. An FMU may ``fork()`` (or start programs); such a
descendant inherits the run's descriptors (the worker's pipe, the run folder's lock) and would
keep the command waiting and the folder locked for its lifetime.

* the worker starts its own session (``setsid``) and becomes a *child subreaper*
  (Linux ``PR_SET_CHILD_SUBREAPER``): an orphaned descendant is re-parented to the worker, not to
  init, so it stays in the worker's process tree even after it started a session of its own;
* :func:`kill_tree` ends a process's descendants (stopped first, so none can fork meanwhile);
  the worker calls it on itself before it exits, the supervisor before it kills the worker;
* :func:`kill_session` ends what is left in the worker's session after the worker has gone
  (a worker killed by SIGKILL had no chance to end its tree).

Linux reads ``/proc``; elsewhere only the process group is signalled.

May import: the standard library only."""
from __future__ import annotations

import ctypes
import os
import signal
import sys

_LINUX = sys.platform.startswith("linux")


def become_subreaper() -> bool:
    """``prctl(PR_SET_CHILD_SUBREAPER, 1)`` for this process (False where not available)."""
    if not _LINUX:
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(36, 1, 0, 0, 0) == 0          # 36 = PR_SET_CHILD_SUBREAPER
    except Exception:
        return False


def _stat(pid: int):
    """(ppid, pgrp, session) of ``pid`` from /proc, or None (also for a zombie: it is dead)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            data = fh.read()
    except OSError:
        return None
    fields = data[data.rfind(b")") + 2:].split()
    if not fields or fields[0] in (b"Z", b"X"):
        return None
    try:
        return int(fields[1]), int(fields[2]), int(fields[3])
    except (IndexError, ValueError):
        return None


def _table() -> dict:
    """{pid: (ppid, pgrp, session)} of every process visible in /proc."""
    out = {}
    try:
        names = os.listdir("/proc")
    except OSError:
        return out
    for name in names:
        if name.isdigit():
            st = _stat(int(name))
            if st is not None:
                out[int(name)] = st
    return out


def descendants(pid: int) -> list:
    """The processes below ``pid`` (children first), from one scan of /proc."""
    if not _LINUX:
        return []
    kids: dict = {}
    for p, (ppid, _, _) in _table().items():
        kids.setdefault(ppid, []).append(p)
    out, todo = [], [pid]
    while todo:
        for c in kids.get(todo.pop(), ()):
            if c not in out and c != pid:
                out.append(c)
                todo.append(c)
    return out


def _signal_all(pids, sig) -> None:
    for p in pids:
        try:
            os.kill(p, sig)
        except (ProcessLookupError, PermissionError):
            pass


def kill_tree(pid: int, include_self: bool = False, rounds: int = 5) -> int:
    """SIGSTOP then SIGKILL every descendant of ``pid`` (and ``pid`` itself if asked), repeated
    until a scan finds none (a child forked between two scans is caught by the next). Returns how
    many processes were signalled."""
    seen = set()
    for _ in range(rounds):
        found = [p for p in descendants(pid) if p != os.getpid()]
        if not found:
            break
        _signal_all(found, signal.SIGSTOP)
        _signal_all(found, signal.SIGKILL)
        seen.update(found)
    if include_self:
        _signal_all([pid], signal.SIGKILL)
    return len(seen)


def reap() -> None:
    """Collect the exit status of this process's ended children (a subreaper inherits them;
    the worker only: it has no children of its own to keep)."""
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        except OSError:
            return
        if pid == 0:
            return


def kill_session(sid: int, rounds: int = 5) -> int:
    """SIGKILL every process whose session or process group is ``sid`` (the worker's pid after it
    ended: Linux never hands that number out again while such a process is alive)."""
    me = os.getpid()
    seen = set()
    for _ in range(rounds):
        if _LINUX:
            found = [p for p, (_, pgrp, sess) in _table().items()
                     if p != me and (sess == sid or pgrp == sid)]
        else:
            found = []
            try:
                os.killpg(sid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError, OSError):
                pass
        if not found:
            break
        _signal_all(found, signal.SIGSTOP)
        _signal_all(found, signal.SIGKILL)
        seen.update(found)
    return len(seen)
