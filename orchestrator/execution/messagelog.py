"""Execution: ``fmu_messages.log`` of a run -- one line per FMU message (and per Python warning or
FMI Warning status), line-buffered so a crash right after a message keeps it, capped at
``MAX_FMU_LOG_BYTES`` (:mod:`pppauv_cosim.limits`), each message within ``MAX_MESSAGE_CHARS``
(then a note): past the cap one truncation note is written
and later messages are only counted (``status.json`` ``fmu_messages_dropped``). A write error
(a full disk) stops the log, never the run.

May import: limits."""
from __future__ import annotations

from pathlib import Path

from .. import limits

NAME = "fmu_messages.log"


class MessageLog:
    """``log(instance, text)`` appends ``instance: text`` (text on one line)."""

    def __init__(self, run_dir, limit: int | None = None):
        self.path = Path(run_dir) / NAME
        self.limit = limits.get("MAX_FMU_LOG_BYTES") if limit is None else limit
        self._fh = None
        self.bytes = 0
        self.lines = 0
        self.dropped = 0
        self.error = None

    def __call__(self, inst, line) -> None:
        text = f"{inst}: {' '.join(limits.cut(str(line)).splitlines())}\n"
        if self.dropped or self.error is not None:
            self.dropped += 1
            return
        n = len(text.encode("utf-8", "replace"))
        if self.limit and self.bytes + n > self.limit:
            self.dropped = 1
            self._write(f"[pppauv-cosim] fmu_messages.log truncated here after {self.lines} "
                        f"lines ({self.bytes} bytes; {limits.describe('MAX_FMU_LOG_BYTES')}); "
                        "later messages are counted in status.json (fmu_messages_dropped)\n")
            return
        if self._write(text):
            self.bytes += n
            self.lines += 1

    def _write(self, text) -> bool:
        try:
            if self._fh is None:
                self._fh = open(self.path, "a", encoding="utf-8", errors="replace", buffering=1)
            self._fh.write(text)
            return True
        except OSError as exc:
            self.error = exc
            self.dropped += 1
            return False

    def close(self) -> None:
        if self._fh is None:
            return
        if self.dropped > 1 and self.error is None:
            self._write(f"[pppauv-cosim] {self.dropped} messages after the cap were dropped\n")
        try:
            self._fh.close()
        except OSError:
            pass
        self._fh = None
