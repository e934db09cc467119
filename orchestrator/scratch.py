"""Private temporary folders of a process (extracted FMUs, an extracted .ssp) that do not outlive
it for long: :func:`private_dir` makes one (``mkdtemp``: 0700) and holds an OS lock on a file
inside (``.owner``, ``flock``) for the life of the process -- a forked worker shares it -- and
removes it at a normal exit. A process killed by a signal (SIGKILL, a SIGHUP nobody handled)
cannot do that; the next :func:`private_dir` of the same prefix removes every folder of that
prefix in the temporary directory whose lock it can take (its owner has ended) and that is
older than :data:`MIN_AGE` seconds (a folder being made has no lock yet).

May import: the standard library only."""
from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import time
from pathlib import Path

OWNER = ".owner"
MIN_AGE = 60.0
_HELD: list = []          # open descriptors holding the locks (never closed while we live)


def _lock(fd: int, block: bool = False) -> bool:
    try:
        import fcntl
    except ImportError:       # no flock (Windows): never treat a folder as left over
        return block
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if block else fcntl.LOCK_NB))
        return True
    except OSError:
        return False


def sweep(prefix: str, root=None) -> list:
    """Remove the folders ``<root>/<prefix>*`` of this user whose owner lock is free. Returns
    the removed paths."""
    root = Path(root or tempfile.gettempdir())
    removed = []
    try:
        entries = [e for e in root.iterdir() if e.name.startswith(prefix)]
    except OSError:
        return removed
    for d in entries[:1000]:
        try:
            st = d.lstat()
            if not d.is_dir() or d.is_symlink() or st.st_uid != os.getuid() \
                    or time.time() - st.st_mtime < MIN_AGE:
                continue
            fd = os.open(d / OWNER, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
        except (OSError, AttributeError):
            continue
        try:
            if _lock(fd):
                shutil.rmtree(d, ignore_errors=True)
                removed.append(d)
        finally:
            os.close(fd)
    return removed


def private_dir(prefix: str) -> str:
    """A new private folder ``<tmp>/<prefix>XXXX`` owned by this process (see the module)."""
    sweep(prefix)
    d = tempfile.mkdtemp(prefix=prefix)
    fd = os.open(os.path.join(d, OWNER), os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
    _lock(fd, block=True)
    os.write(fd, f"{os.getpid()}\n".encode("ascii"))
    _HELD.append(fd)
    atexit.register(shutil.rmtree, d, True)
    return d
