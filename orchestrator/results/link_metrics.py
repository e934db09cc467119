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
* the figure ``slot_error.png`` (e_slot of every follower with its link's arrivals and losses)
  is :func:`pppauv_cosim.results.plots.plot_slot_error`.

Samples are the recorded (decimated) series, so an arrival time in ``link.csv`` is the first
recorded time at or after the delivery.

May import: the standard library, numpy (no other results module: metrics and plots import this).
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

LINK_CSV = "link.csv"
LINK_COLUMNS = ("time", "receiver", "event", "packet_time", "age", "packets_sent",
                "packets_received", "packets_lost")


def _arr(series, key):
    v = series.get(key)
    return None if v is None else np.asarray(v, dtype=float)


def _value(system, inst_name, var):
    inst = (getattr(system, "instances", None) or {}).get(inst_name) if inst_name else None
    if inst is None:
        return None
    try:
        return inst.value(var)
    except Exception:
        return None


def _source(system, inst_name, var):
    try:
        return system.source_of(inst_name, var)
    except Exception:
        return None


def _roles(system):
    """(leader, followers): the leader is the vehicle whose reference has side 0 (as
    results.figures.formation_roles); (None, []) for fewer than two vehicles."""
    vs = list(getattr(system, "vehicles", []) or [])
    if len(vs) < 2:
        return None, []
    leader = next((v for v in vs if _value(system, v.reference, "side") is not None
                   and int(_value(system, v.reference, "side")) == 0), None)
    if leader is None:
        return None, []
    return leader, [v for v in vs if v is not leader]


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _n(v, digits=3) -> str:
    return "-" if v is None else f"{v:.{digits}g}"


def slot_of(system, vehicle):
    """(a, b) [m] of the follower's slot in the leader's course frame, or None."""
    ref = vehicle.reference
    a, b = _value(system, ref, "a"), _value(system, ref, "b")
    if a is not None and b is not None and _value(system, ref, "L_time") is not None:
        return float(a), float(b)
    side = _value(system, ref, "side")
    R_f, beta = _value(system, ref, "R_f"), _value(system, ref, "beta_f")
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
    c = _source(system, vehicle.reference, "L_time")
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
            w.writerow([_cell(r.get(c)) for c in LINK_COLUMNS])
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
             + "; ".join(f"{n} max {_n(x['max'], 3)} m, RMS {_n(x['rms'], 3)} m"
                         for n, x in res.items())]
    if stats:
        write_link_csv(Path(run_dir) / LINK_CSV, link_events(series, system))
        lines.append("acoustic links (" + LINK_CSV + "): " + "; ".join(
            f"{n}: sent {s['sent']}, received {s['received']}, lost {s['lost']}, max age "
            f"{_n(s['max_age'], 3)} s" for n, s in stats.items()))
    return lines, {"after_t": after, "slot_error": res, "links": stats or None,
                   "file": LINK_CSV if stats else None}
