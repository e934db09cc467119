"""Results: the formation measured against the *actual* leader and the acoustic links (SPEC §13.1).

* :func:`slot_errors` ``(series, system) -> {follower: e_slot}`` -- e_slot,i(t) = ‖p_i − (p_L +
  Rz(χ_L)[a_i, b_i, 0]ᵀ)‖ with the leader plant's recorded position and its course over ground
  χ_L = atan2(ẏ_L, ẋ_L) (ψ_L while it is at rest); the slot (a_i, b_i) from the follower's
  reference block: FollowerReference ``a``, ``b`` or FormationReference ``R_f``, ``beta_f``,
  ``side`` (SPEC §2), so both formation modes are measured the same way;
* :func:`link_stats` -- per follower fed by an AcousticLink: packets sent, received, lost (the
  link's counters at the end), the largest ``age`` of the packet in use;
* :func:`link_events` -- the rows of ``link.csv``: every packet arrival (a new ``L_time``) and
  every loss (an increment of ``packets_lost``) at the first recorded sample that shows it;
* :func:`apply` -- the metrics hook: fills ``slot_error_max`` and ``slot_error_rms`` (over the
  rows' after-window) in every row of a follower, writes ``link.csv``, returns the summary lines
  and the JSON block;
* :func:`plot_slot_error` -- ``slot_error.png``: e_slot of every follower over time with the
  packet arrivals (ticks) and the losses (crosses) of its link.

Samples are the recorded (decimated) series, so an arrival time in ``link.csv`` is the first
recorded time at or after the delivery.

May import: numpy, matplotlib, results.metrics, results.figures.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from . import metrics as M

LINK_CSV = "link.csv"
LINK_COLUMNS = ("time", "receiver", "event", "packet_time", "age", "packets_sent",
                "packets_received", "packets_lost")


def _arr(series, key):
    v = series.get(key)
    return None if v is None else np.asarray(v, dtype=float)


def _roles(system):
    from .figures import formation_roles
    return formation_roles(system)


def slot_of(system, vehicle):
    """(a, b) [m] of the follower's slot in the leader's course frame, or None."""
    ref = vehicle.reference
    a, b = M._value(system, ref, "a"), M._value(system, ref, "b")
    if a is not None and b is not None and M._value(system, ref, "L_time") is not None:
        return float(a), float(b)
    side = M._value(system, ref, "side")
    R_f, beta = M._value(system, ref, "R_f"), M._value(system, ref, "beta_f")
    if side is None or R_f is None or beta is None or int(side) == 0:
        return None
    return -float(R_f) * math.cos(float(beta)), int(side) * float(R_f) * math.sin(float(beta))


def leader_course(series, leader):
    """χ_L(t): the course over ground of the leader plant (its heading while at rest)."""
    xd, yd = _arr(series, f"{leader.plant}.x_dot"), _arr(series, f"{leader.plant}.y_dot")
    psi = _arr(series, f"{leader.plant}.psi")
    if xd is None or yd is None:
        return psi
    chi = np.arctan2(yd, xd)
    if psi is not None:
        chi = np.where((xd == 0.0) & (yd == 0.0), psi, chi)
    return chi


def slot_errors(series, system) -> dict:
    """{follower name: e_slot array over series['time']} (SPEC §13.1); {} without a leader."""
    leader, followers = _roles(system)
    if leader is None:
        return {}
    pl = [_arr(series, f"{leader.plant}.{c}") for c in ("x", "y", "z")]
    chi = leader_course(series, leader)
    if any(p is None for p in pl) or chi is None:
        return {}
    c, s = np.cos(chi), np.sin(chi)
    out = {}
    for v in followers:
        ab = slot_of(system, v)
        p = [_arr(series, f"{v.plant}.{k}") for k in ("x", "y", "z")]
        if ab is None or any(q is None for q in p):
            continue
        a, b = ab
        dx = p[0] - (pl[0] + c * a - s * b)
        dy = p[1] - (pl[1] + s * a + c * b)
        dz = p[2] - pl[2]
        out[v.name] = np.sqrt(dx * dx + dy * dy + dz * dz)
    return out


def link_of(system, vehicle):
    """Name of the AcousticLink instance feeding the follower's reference, or None."""
    c = M._source(system, vehicle.reference, "L_time")
    return None if c is None else c.src


def has_link(system) -> bool:
    """Whether a follower of the formation is fed by an AcousticLink."""
    _, followers = _roles(system)
    return any(link_of(system, v) is not None for v in followers)


def link_stats(series, system) -> dict:
    """{follower: {link, sent, received, lost, max_age}} for the followers fed by a link."""
    _, followers = _roles(system)
    out = {}
    for v in followers:
        link = link_of(system, v)
        if link is None:
            continue
        st = {"link": link}
        for k in ("sent", "received", "lost"):
            x = _arr(series, f"{link}.packets_{k}")
            st[k] = int(x[-1]) if x is not None and x.size else None
        age = _arr(series, f"{v.reference}.age")
        st["max_age"] = (float(np.max(age[age >= 0])) if age is not None and np.any(age >= 0)
                         else None)
        out[v.name] = st
    return out


def link_events(series, system) -> list:
    """Rows (dicts of LINK_COLUMNS) of the packet arrivals and losses, in time order."""
    t = _arr(series, "time")
    _, followers = _roles(system)
    rows = []
    for v in followers:
        link = link_of(system, v)
        if link is None or t is None:
            continue
        lt = _arr(series, f"{link}.L_time")
        cnt = {k: _arr(series, f"{link}.packets_{k}") for k in ("sent", "received", "lost")}
        if lt is None:
            continue
        prev_lt, prev_lost = -1.0, 0.0
        for j in range(t.size):
            counts = {f"packets_{k}": (int(x[j]) if x is not None else None)
                      for k, x in cnt.items()}
            if lt[j] != prev_lt and lt[j] >= 0:
                rows.append({"time": float(t[j]), "receiver": v.name, "event": "received",
                             "packet_time": float(lt[j]), "age": float(t[j] - lt[j]), **counts})
                prev_lt = lt[j]
            lost = cnt["lost"]
            if lost is not None and lost[j] > prev_lost:
                for _ in range(int(lost[j] - prev_lost)):
                    rows.append({"time": float(t[j]), "receiver": v.name, "event": "lost",
                                 "packet_time": None, "age": None, **counts})
                prev_lost = lost[j]
    rows.sort(key=lambda r: (r["time"], r["receiver"]))
    return rows


def write_link_csv(path, rows) -> Path:
    path = Path(path)
    with open(path, "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(LINK_COLUMNS)
        for r in rows:
            w.writerow([M._cell(r.get(c)) for c in LINK_COLUMNS])
    return path


def apply(run_dir, rows: list, series, system):
    """Fill slot_error_max / slot_error_rms in the metrics rows, write link.csv when a link
    exists; returns (summary lines, JSON block or None)."""
    errs = slot_errors(series, system)
    if not errs:
        return [], None
    t = _arr(series, "time")
    after = rows[0]["after_t"] if rows else float(t[0])
    m = t >= after
    res = {}
    for name, e in errs.items():
        ee = e[m] if np.any(m) else e
        res[name] = {"max": float(np.max(ee)), "rms": float(np.sqrt(np.mean(ee * ee)))}
    for r in rows:
        if r["vehicle"] in res:
            r["slot_error_max"] = res[r["vehicle"]]["max"]
            r["slot_error_rms"] = res[r["vehicle"]]["rms"]
    stats = link_stats(series, system)
    lines = [f"slot error vs the actual leader (SPEC §13.1) over t >= {after:.6g} s: "
             + "; ".join(f"{n} max {M._n(x['max'], 3)} m, RMS {M._n(x['rms'], 3)} m"
                         for n, x in res.items())]
    if stats:
        write_link_csv(Path(run_dir) / LINK_CSV, link_events(series, system))
        lines.append("acoustic links (" + LINK_CSV + "): " + "; ".join(
            f"{n}: sent {s['sent']}, received {s['received']}, lost {s['lost']}, max age "
            f"{M._n(s['max_age'], 3)} s" for n, s in stats.items()))
    return lines, {"after_t": after, "slot_error": res, "links": stats or None,
                   "file": LINK_CSV if stats else None}


def plot_slot_error(ctx, vehicles, path: Path):
    """slot_error.png: e_slot per follower with its link's arrivals and losses."""
    from .plots import _figure, _save

    errs = slot_errors(ctx.series, ctx.system)
    if not errs:
        return None
    events = link_events(ctx.series, ctx.system)
    fig, axes = _figure(len(errs), 1, width=11.0, height_per_row=2.4, cache=None,
                        key="slot_error")
    axes = np.atleast_1d(axes).ravel()
    for ax, (name, e) in zip(axes, errs.items()):
        ctx.line(ax, ctx.t, e, lw=0.8, label=f"{name}: e_slot vs the actual leader")
        ax.set_yscale("log")
        ax.set_ylabel("e_slot [m]")
        rec = [r["time"] for r in events if r["receiver"] == name and r["event"] == "received"]
        lost = [r["time"] for r in events if r["receiver"] == name and r["event"] == "lost"]
        if rec or lost:
            tw = ax.twinx()
            if rec:
                tw.plot(rec, np.ones(len(rec)), "|", color="tab:green", ms=8,
                        label="packet arrivals")
            if lost:
                tw.plot(lost, np.zeros(len(lost)), "x", color="tab:red", ms=4, label="lost")
            tw.set_ylim(-0.5, 1.5)
            tw.set_yticks([0, 1], ["lost", "arrived"])
            tw.legend(loc="upper right", fontsize=7)
        ax.legend(loc="upper left", fontsize=7)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.subplots_adjust(right=0.93)
    return _save(fig, path, ctx.dpi)
