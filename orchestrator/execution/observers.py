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


