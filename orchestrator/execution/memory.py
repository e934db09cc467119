"""Execution: the memory bound of a worker process (``simulation.memory_limit``, MiB; default
half the machine's RAM; 0 = none).

The supervisor reads the worker's resident set (``/proc/<pid>/statm``, one small read per
poll) and kills the worker (with its descendants) when it is over the limit; the run ends
``failed`` with ``kind = "memory_limit"``, naming the block being called, the limit and the
size reached, the rows recorded so far kept. A watchdog on the resident set rather than
``RLIMIT_AS``: the address space of a healthy worker is several times its resident memory
(thread stacks, malloc arenas, mapped FMU libraries), so an address-space limit fails healthy
runs at unpredictable sizes, and an FMU sees it as a NULL from ``malloc`` -- usually a crash
with no name -- instead of a report. A poll interval lets an FMU overshoot the limit by what it
can allocate in one poll (50 ms).

May import: the standard library only."""
from __future__ import annotations

import os

MIB = 1 << 20


def machine_ram() -> int | None:
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def limit_bytes(memory_limit) -> int:
    """The limit in force for ``simulation.memory_limit`` (None = half the RAM; 0 = none)."""
    if memory_limit is None:
        ram = machine_ram()
        return ram // 2 if ram else 0
    return int(memory_limit * MIB)


def describe(memory_limit) -> str:
    lim = limit_bytes(memory_limit)
    shown = f"{lim / MIB:.0f} MiB"
    if memory_limit is None:
        return f"simulation.memory_limit = {shown} (the default: half the machine's RAM)"
    return f"simulation.memory_limit = {shown}"


_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def rss_bytes(pid: int) -> int | None:
    """Resident set of ``pid`` (Linux /proc), None where it cannot be read."""
    try:
        with open(f"/proc/{pid}/statm", "rb") as fh:
            return int(fh.read().split()[1]) * _PAGE
    except (OSError, ValueError, IndexError):
        return None
