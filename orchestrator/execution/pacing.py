"""Execution: real-time pacing of the master loop (cosim-cli ``--real-time``, ecos ``--rtf``).

With ``simulation.real_time = F`` (CLI ``--real-time [F]``, F = 1 by default) the master calls
the :class:`Pacer` after every macro step: simulated time t is due at wall time
``wall0 + (t - start) / F``; ahead of schedule it sleeps until then, behind schedule it goes on at
once (no catching-up burst is needed: the schedule is absolute, so a late step does not shift the
later ones) and the lag ``wall - due`` is recorded. :meth:`Pacer.report` gives the requested and
the achieved factor (simulated s per wall s from the first step to the last) and the largest lag;
the run writes them to ``status.json`` (``real_time``). A lag above :data:`LAG_WARN` seconds is a
warning once during the run (the run cannot keep up at this factor) and again at the end.

May import: nothing of the package (time only).
"""
from __future__ import annotations

import time

#: lag behind the schedule [s] above which the run "cannot keep up" (a warning)
LAG_WARN = 0.5


SLICE = 0.05   # longest single sleep [s]: a stop request is seen within this


class Pacer:
    """Sleeps so that simulated time advances at ``factor`` x wall-clock time.

    ``clock``/``sleep`` are injectable (tests); ``warn(msg)`` is called once when the lag first
    exceeds :data:`LAG_WARN`."""

    def __init__(self, factor: float, t0: float, warn=None, clock=time.perf_counter,
                 sleep=time.sleep, stop=None):
        if not factor > 0:
            raise ValueError(f"real-time factor must be > 0, got {factor!r}")
        self.factor = float(factor)
        self.t0 = float(t0)
        self.warn = warn or (lambda msg: None)
        self.clock = clock
        self.sleep = sleep
        self.stop = stop        # None: one sleep per wait; else slices, until stop() is true
        self.wall0 = None
        self.max_lag = 0.0
        self.max_lag_t = None
        self.t_last = self.t0
        self.wall_last = None
        self.slept = 0.0
        self._warned = False

    def start(self) -> None:
        """The schedule starts now (call right before the first macro step)."""
        self.wall0 = self.clock()
        self.wall_last = self.wall0

    def __call__(self, t: float) -> None:
        """Simulated time t has been reached: wait until it is due, or record the lag."""
        if self.wall0 is None:
            self.start()
        due = self.wall0 + (t - self.t0) / self.factor
        now = self.clock()
        d = due - now
        if d > 0.0:
            began = now
            if self.stop is None:
                self.sleep(d)
            while self.stop is not None and d > 0.0 and not self.stop():
                self.sleep(min(d, SLICE))          # a stop request ends the wait
                d = due - self.clock()
            now = self.clock()
            self.slept += now - began
        else:
            lag = -d
            if lag > self.max_lag:
                self.max_lag = lag
                self.max_lag_t = t
                if lag > LAG_WARN and not self._warned:
                    self._warned = True
                    self.warn(f"warning: real time: the run cannot keep up with factor "
                              f"{self.factor:g} (at t = {t:.6g} s it is {lag:.3g} s behind "
                              "schedule)")
        self.t_last = t
        self.wall_last = now

    def report(self) -> dict:
        """``{"factor", "achieved", "max_lag_s", "max_lag_at", "kept_up", "slept_s"}`` --
        achieved = simulated s per wall s over the paced part of the run."""
        wall = (self.wall_last - self.wall0) if self.wall0 is not None else 0.0
        sim = self.t_last - self.t0
        return {"factor": self.factor,
                "achieved": (sim / wall) if wall > 0 else None,
                "max_lag_s": self.max_lag,
                "max_lag_at": self.max_lag_t,
                "kept_up": self.max_lag <= LAG_WARN,
                "slept_s": self.slept}


def summary_line(rep: dict | None) -> str | None:
    """One line for the run summary, or None when the run was not paced."""
    if not rep:
        return None
    ach = rep.get("achieved")
    ach_s = f"{ach:.4g}" if ach is not None else "n/a"
    line = (f"real time: factor {rep['factor']:g} requested, {ach_s} achieved; largest lag "
            f"behind schedule {rep['max_lag_s']:.3g} s")
    if not rep.get("kept_up", True):
        line += " (could not keep up)"
    return line
