"""Execution: observers of a run (they only read): the :class:`Observer` interface and the
progress bar. The recorder (results.recording) is an observer too.

May import: the standard library, tqdm."""
from __future__ import annotations

import sys



# ----------------------------------------------------------------------------------------------
# observers


class Observer:
    """Watches a run. ``start(master)``, ``sample(t, row)`` at every output sample,
    ``step(t)`` after every macro step (t = the time reached; called only for observers that
    override it), ``progress(m)`` now and then, ``finish(status)``."""

    def start(self, master):
        pass

    def step(self, t):
        pass

    def sample(self, t, row):
        pass

    def progress(self, m):
        pass

    def finish(self, status):
        pass


class ProgressBar(Observer):
    def __init__(self, file=None):
        self.file = file or sys.stderr
        self.bar = None
        self.last = 0

    def start(self, master):
        from tqdm import tqdm

        self.master = master
        self.bar = tqdm(total=master.n_steps, unit="step", file=self.file, mininterval=0.5,
                        dynamic_ncols=True, leave=False, desc=master.system.scenario.stem)

    def progress(self, m):
        if self.bar is not None:
            self.bar.update(m - self.last)
            self.last = m

    def finish(self, status):
        if self.bar is not None:
            self.bar.close()
            self.bar = None




#: seconds between two progress lines when stderr is not a terminal (``$PPPAUV_PROGRESS_SECONDS``)
PROGRESS_SECONDS = 5.0


def progress_seconds() -> float:
    import os

    try:
        return max(0.0, float(os.environ.get("PPPAUV_PROGRESS_SECONDS", PROGRESS_SECONDS)))
    except ValueError:
        return PROGRESS_SECONDS


class ProgressLines:
    """One progress line every ``interval`` wall seconds (stderr not a terminal: a log file, a
    pipe): ``progress: NAME t = 120 / 300 s (40%), 85.2 simulated s per wall s, ETA 2 s``.
    ``update(steps_done)`` is cheap between two lines (one clock read)."""

    def __init__(self, name, start, step, n_steps, file=None, interval=None):
        import time

        self.name, self.start, self.step, self.n = name, start, step, n_steps
        self.file = file or sys.stderr
        self.interval = progress_seconds() if interval is None else interval
        self._clock = time.monotonic
        self.t0 = self._clock()
        self.next = self.t0 + self.interval
        self.lines = 0

    def update(self, m) -> None:
        now = self._clock()
        if now < self.next:
            return
        self.next = now + self.interval
        wall = now - self.t0
        sim = m * self.step
        speed = sim / wall if wall > 0 else float("inf")
        left = (self.n - m) * self.step / speed if speed > 0 else float("inf")
        pct = 100.0 * m / self.n if self.n else 100.0
        try:
            print(f"progress: {self.name} t = {self.start + sim:.6g} / "
                  f"{self.start + self.n * self.step:.6g} s ({pct:.0f}%), {speed:.3g} simulated "
                  f"s per wall s, ETA {left:.0f} s", file=self.file, flush=True)
            self.lines += 1
        except (OSError, ValueError):
            pass


class TextProgress(Observer):
    """:class:`ProgressLines` as an observer of an in-process run."""

    def __init__(self, file=None, interval=None):
        self.file, self.interval, self.lines = file, interval, None

    def start(self, master):
        sim = master.system.simulation
        self.lines = ProgressLines(master.system.scenario.stem, sim.start, sim.step,
                                   master.n_steps, file=self.file, interval=self.interval)

    def progress(self, m):
        if self.lines is not None:
            self.lines.update(m)
