"""Safe reading and extraction of the zip archives pppauv-cosim is given: FMUs and SSP packages
(issue 13). One function checks an archive's members (:func:`check_zip`), one extracts it
(:func:`safe_extract`); the setup phase (``check``), the worker and in-process runs all use them.

Refused, naming the member (a :class:`UnsafeArchive`, turned into a one-line setup error by the
callers):

* a member name that is absolute (``/etc/x``), has a drive letter (``C:x``), a backslash, a NUL,
  or a ``..`` component; the same name twice;
* a symbolic link or a special file (device, FIFO, socket) by its Unix mode in ``external_attr``;
* more than ``MAX_ARCHIVE_MEMBERS`` members, more than ``MAX_ARCHIVE_BYTES`` uncompressed, a
  member above 1 MiB whose compression ratio exceeds ``MAX_COMPRESSION_RATIO`` (a zip bomb);
  see :mod:`pppauv_cosim.limits`.

Extraction writes only regular files and folders below the destination, created without
following links (``O_NOFOLLOW | O_EXCL``), folders 0700 and files 0600 (0700 if the member is
executable). Sizes are enforced while writing: ``zipfile`` stops at the size the archive
declares and then checks the CRC, so a member cannot write more than was checked.

Caches shared between runs (the SSP extraction cache) are private to the user:
:func:`private_dir` creates them 0700 and refuses a folder owned by someone else, and
:func:`verify_extracted` compares an extracted folder with the archive (every member's size and
CRC-32, no extra file) before it is reused.

May import: errors, limits; the standard library.
"""
from __future__ import annotations

import os
import re
import shutil
import stat
import zipfile
import zlib
from pathlib import Path

from .. import limits


def sha256_file(path) -> str:
    """SHA-256 of a file's content (FMU identity, SSP cache keys), read in 1 MiB chunks."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()

#: members below this size are not checked for their compression ratio (small text files of
#: zeros or spaces compress 1000:1 and are harmless)
RATIO_MIN_BYTES = 1 << 20
_DRIVE = re.compile(r"^[A-Za-z]:")
_CHUNK = 1 << 20


class UnsafeArchive(ValueError):
    """A member (or the archive as a whole) that pppauv-cosim refuses. ``str()`` is one line."""

    def __init__(self, message: str, member: str | None = None):
        self.member = member
        super().__init__(" ".join(str(message).split()))


def shown(name: str, n: int = 120) -> str:
    """A member name for a one-line message (control characters escaped, long names cut)."""
    s = name.encode("unicode_escape").decode("ascii")
    return s if len(s) <= n else s[: n - 20] + "..." + s[-17:]


def member_problem(info: zipfile.ZipInfo) -> str | None:
    """Why a member is unsafe to extract, or None."""
    name = info.filename
    if "\x00" in name:
        return "a NUL character in its name"
    if "\\" in name:
        return "a backslash in its name (a Windows path; archives use '/')"
    if name.startswith("/"):
        return "an absolute path"
    if _DRIVE.match(name):
        return "a drive letter in its path"
    if ".." in name.split("/"):
        return "a '..' component in its path (it would be written outside the folder)"
    mode = (info.external_attr >> 16) & 0xFFFF
    kind = stat.S_IFMT(mode)
    if kind == stat.S_IFLNK:
        return "a symbolic link"
    if kind and kind not in (stat.S_IFREG, stat.S_IFDIR):
        return "a special file (device, FIFO or socket)"
    return None


def check_zip(zf: zipfile.ZipFile) -> list:
    """Check every member of an open archive (see the module docstring); returns the infolist.
    Raises :class:`UnsafeArchive`."""
    infos = zf.infolist()
    if limits.exceeded("MAX_ARCHIVE_MEMBERS", len(infos)):
        raise UnsafeArchive(f"the archive has {len(infos)} members ("
                            f"{limits.describe('MAX_ARCHIVE_MEMBERS')})")
    seen = set()
    total = 0
    ratio = limits.get("MAX_COMPRESSION_RATIO")
    for info in infos:
        problem = member_problem(info)
        if problem:
            raise UnsafeArchive(f"member '{shown(info.filename)}' has {problem}", info.filename)
        key = info.filename.rstrip("/")
        if key in seen:
            raise UnsafeArchive(f"member '{shown(info.filename)}' appears twice", info.filename)
        seen.add(key)
        total += info.file_size
        if ratio and info.file_size > RATIO_MIN_BYTES and \
                info.file_size > ratio * max(1, info.compress_size):
            r = info.file_size / max(1, info.compress_size)
            raise UnsafeArchive(f"member '{shown(info.filename)}' expands {r:.0f}-fold "
                                f"({info.compress_size} -> {info.file_size} bytes; a zip bomb?) "
                                f"({limits.describe('MAX_COMPRESSION_RATIO')})", info.filename)
    if limits.exceeded("MAX_ARCHIVE_BYTES", total):
        raise UnsafeArchive(f"the archive expands to {total} bytes "
                            f"({limits.describe('MAX_ARCHIVE_BYTES')})")
    return infos


def check_file(path) -> list:
    """Open ``path`` as a zip and :func:`check_zip` it (zipfile errors propagate)."""
    with zipfile.ZipFile(path) as zf:
        return check_zip(zf)


def _mode(info) -> int:
    mode = (info.external_attr >> 16) & 0o777
    return 0o700 if mode & 0o111 else 0o600


def safe_extract(path, dest, members=None) -> Path:
    """Extract the archive ``path`` into the new folder ``dest`` (created 0700; must not exist)
    after :func:`check_zip` (of every member). ``members``: a predicate on the member name
    (``"binaries/linux64/x.so"``); only the members it accepts are written (None: all). On any
    error the partly written folder is removed."""
    dest = Path(dest)
    os.mkdir(dest, 0o700)
    try:
        with zipfile.ZipFile(path) as zf:
            infos = check_zip(zf)
            for info in infos:
                parts = [p for p in info.filename.split("/") if p not in ("", ".")]
                if not parts or (members is not None and not members("/".join(parts))):
                    continue
                target = dest.joinpath(*parts)
                parent = dest
                for p in (parts if info.is_dir() else parts[:-1]):
                    parent = parent / p
                    try:
                        os.mkdir(parent, 0o700)
                    except FileExistsError:
                        if not stat.S_ISDIR(os.lstat(parent).st_mode):
                            raise UnsafeArchive(f"member '{shown(info.filename)}' goes through "
                                                f"'{p}', which is a file", info.filename)
                if info.is_dir():
                    continue
                flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
                fd = os.open(target, flags, _mode(info))
                with os.fdopen(fd, "wb") as out, zf.open(info) as src:
                    shutil.copyfileobj(src, out, _CHUNK)
    except BaseException:
        shutil.rmtree(dest, ignore_errors=True)
        raise
    return dest


def verify_extracted(path, folder, ignore=()) -> str | None:
    """Why ``folder`` is not exactly the extracted archive ``path`` (a member missing, of another
    size or CRC-32, a file the archive does not have, a link), or None if it is."""
    folder = Path(folder)
    with zipfile.ZipFile(path) as zf:
        infos = check_zip(zf)
    want = {}
    for info in infos:
        parts = [p for p in info.filename.split("/") if p not in ("", ".")]
        if parts and not info.is_dir():
            want["/".join(parts)] = info
    have = set()
    for dirpath, dirnames, filenames in os.walk(folder):
        for n in list(dirnames) + list(filenames):
            full = os.path.join(dirpath, n)
            st = os.lstat(full)
            rel = os.path.relpath(full, folder).replace(os.sep, "/")
            if rel in ignore:
                continue
            if stat.S_ISLNK(st.st_mode):
                return f"'{shown(rel)}' is a link"
            if stat.S_ISREG(st.st_mode):
                have.add(rel)
            elif not stat.S_ISDIR(st.st_mode):
                return f"'{shown(rel)}' is not a regular file"
    extra = sorted(have - set(want))
    if extra:
        return f"'{shown(extra[0])}' is not in the archive"
    for rel, info in want.items():
        full = folder / rel
        try:
            if os.lstat(full).st_size != info.file_size:
                return f"'{shown(rel)}' differs from the archive (size)"
            crc = 0
            with open(full, "rb") as fh:
                for chunk in iter(lambda: fh.read(_CHUNK), b""):
                    crc = zlib.crc32(chunk, crc)
        except OSError:
            return f"'{shown(rel)}' is missing"
        if crc != info.CRC:
            return f"'{shown(rel)}' differs from the archive (CRC-32)"
    return None


class UnsafeCache(OSError):
    """A cache folder that is not private to this user."""


def private_dir(path) -> Path:
    """``path`` as a folder private to this user: created 0700 if missing; an existing one must
    be a real folder (no link) owned by this user and not writable by others (else
    :class:`UnsafeCache`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.mkdir(path, 0o700)
    except FileExistsError:
        pass
    st = os.lstat(path)
    if not stat.S_ISDIR(st.st_mode):
        raise UnsafeCache(f"{path} is not a folder (a link or a file)")
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        raise UnsafeCache(f"{path} belongs to user id {st.st_uid}, not to this user")
    if st.st_mode & 0o022:
        raise UnsafeCache(f"{path} is writable by other users (mode {stat.S_IMODE(st.st_mode):o})")
    return path


def owned_private(path) -> bool:
    """Whether ``path`` is a folder (no link) of this user that others cannot write to."""
    try:
        st = os.lstat(path)
    except OSError:
        return False
    return (stat.S_ISDIR(st.st_mode) and not st.st_mode & 0o022 and
            (not hasattr(os, "getuid") or st.st_uid == os.getuid()))
