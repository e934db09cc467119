"""The full-rate min/max envelope of a run's signals, for the figures.

The recorded time series holds one sample per ``simulation.output_interval``; a peak between two
samples (the largest U is often one macro step long) is missing from it. The online metrics
(:mod:`pppauv_cosim.results.online_metrics`) see every macro step and keep, per recorded row,
the min and max of e, U, τ and Ud − Ûd since the previous row. :func:`for_run` gives them as an
:class:`Envelope`; :func:`save` writes them to ``envelope.npz`` in the run folder, so that
``pppauv-cosim plot RUN_DIR`` draws the same bands later.

May import: numpy, the standard library.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

FILE = "envelope.npz"
CHANNELS = ("x", "y", "z", "theta", "psi")
KINDS = ("e", "U", "tau", "residual")


class Envelope:
    """``get(vehicle, channel, kind)`` -> (row time t, lo, hi) or None; ``kind`` one of
    :data:`KINDS` (e on the row time; U, τ, residual are the controller's outputs: subtract
    the vehicle's output lag for their sample time, as the figures do)."""

    def __init__(self, data: dict):
        self.t = np.asarray(data["t"], dtype=float)
        self.vehicles = list(data["vehicles"])
        self.lo = {k: np.asarray(v, dtype=float) for k, v in data["lo"].items()}
        self.hi = {k: np.asarray(v, dtype=float) for k, v in data["hi"].items()}
        self._col = {v: i for i, v in enumerate(self.vehicles)}

    def get(self, vehicle: str, channel: str, kind: str):
        i = self._col.get(vehicle)
        if i is None or kind not in self.lo or channel not in CHANNELS:
            return None
        j = i * len(CHANNELS) + CHANNELS.index(channel)
        lo, hi = self.lo[kind][:, j], self.hi[kind][:, j]
        if not np.any(np.isfinite(lo)):
            return None
        return self.t, lo, hi

    def extreme(self, vehicle: str, channel: str, kind: str) -> float | None:
        """max |x| over the run (what the metrics' max|x| is)."""
        got = self.get(vehicle, channel, kind)
        if got is None:
            return None
        _, lo, hi = got
        with np.errstate(invalid="ignore"):
            return float(np.nanmax(np.maximum(np.abs(lo), np.abs(hi))))


def save(env: Envelope, run_dir) -> Path:
    p = Path(run_dir) / FILE
    arrays = {"t": env.t, "vehicles": np.array(env.vehicles)}
    for k in env.lo:
        arrays[f"lo_{k}"] = env.lo[k]
        arrays[f"hi_{k}"] = env.hi[k]
    tmp = p.with_name(p.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(p)
    return p


def load(run_dir) -> Envelope | None:
    p = Path(run_dir) / FILE
    if not p.is_file():
        return None
    with np.load(p, allow_pickle=False) as z:
        data = {"t": z["t"], "vehicles": [str(x) for x in z["vehicles"]],
                "lo": {k: z[f"lo_{k}"] for k in KINDS if f"lo_{k}" in z},
                "hi": {k: z[f"hi_{k}"] for k in KINDS if f"hi_{k}" in z}}
    return Envelope(data)


def for_run(system, run_dir=None) -> Envelope | None:
    """The envelope of the online metrics of ``system`` (written to ``envelope.npz`` when a
    ``run_dir`` is given), else the one saved in ``run_dir``, else None."""
    om = getattr(system, "online_metrics", None)
    data = om.envelope() if om is not None and hasattr(om, "envelope") else None
    if data is not None:
        env = Envelope(data)
        if run_dir is not None:
            try:
                save(env, run_dir)
            except OSError:
                pass
        return env
    return load(run_dir) if run_dir is not None else None
