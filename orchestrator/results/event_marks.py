"""Marks of the applied scenario events on time-series plots (issue 15).

``mark_events(axes, events)`` draws a dotted vertical line at the time of every applied event
(``events.csv`` of the run folder: columns time, target, action, value, value_before, ...) on
each axes, and on the top row a small label ``action variable value`` (events of one time on
one variable of several instances are one label, ``×N``). Only events inside an axes' time
range are drawn and its limits are kept, so a zoomed window (the plots' "after" column) is not
widened. ``events``: the records, or the path of ``events.csv`` (a missing file = no events).

May import: numpy, matplotlib objects handed in (no pyplot state).
"""
from __future__ import annotations

import csv
from pathlib import Path

COLOR = "0.35"


def load_events(src) -> list:
    """events.csv (or records already loaded) -> [{'time': float, 'target', 'action', 'value'}]."""
    if src is None:
        return []
    if isinstance(src, (list, tuple)):
        return list(src)
    p = Path(src)
    if p.is_dir():
        p = p / "events.csv"
    if not p.is_file():
        return []
    out = []
    with open(p, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            try:
                row["time"] = float(row["time"])
            except (KeyError, TypeError, ValueError):
                continue
            out.append(row)
    return out


def _labels(events) -> list:
    """[(time, label)]: one per (time, action, variable, value)."""
    groups: dict = {}
    for e in events:
        var = str(e.get("target", "")).partition(".")[2] or str(e.get("target", ""))
        val = e.get("value", "")
        try:
            val = f"{float(val):g}"
        except (TypeError, ValueError):
            val = str(val or "")
        key = (float(e["time"]), str(e.get("action", "")), var, val)
        groups[key] = groups.get(key, 0) + 1
    out = []
    for (t, action, var, val), n in groups.items():
        text = f"{action} {var}" + (f" {val}" if val else "") + (f" ×{n}" if n > 1 else "")
        out.append((t, text))
    return out


def mark_events(axes, events, label: bool = True) -> int:
    """Mark ``events`` on ``axes`` (an Axes, a list or a 2-D array of them; the first row gets
    the labels). Returns the number of axes marked."""
    evs = load_events(events)
    if not evs:
        return 0
    import numpy as np

    arr = np.atleast_2d(np.asarray(axes, dtype=object))
    times = sorted({float(e["time"]) for e in evs})
    labels = _labels(evs) if label else []
    n = 0
    for i, row in enumerate(arr):
        for ax in row:
            if ax is None or not hasattr(ax, "axvline"):
                continue
            lo, hi = ax.get_xlim()
            inside = [t for t in times if lo <= t <= hi]
            if not inside:
                continue
            ylim = ax.get_ylim()
            for t in inside:
                ax.axvline(t, color=COLOR, lw=0.8, ls=":", zorder=0.5)
            if i == 0:      # labels staggered in three lines so neighbours do not overlap
                k = 0
                for t, text in sorted(labels):
                    if lo <= t <= hi:
                        ax.annotate(text, xy=(t, 1.0), xycoords=("data", "axes fraction"),
                                    xytext=(2, -2 - 8 * (k % 3)), textcoords="offset points",
                                    fontsize=6.5, color=COLOR, va="top", ha="left")
                        k += 1
            ax.set_xlim(lo, hi)
            ax.set_ylim(*ylim)
            n += 1
    return n
