"""Metrics of a run: per vehicle and channel, as a table (``metrics.csv``, ``metrics.json``), a
comparison table when the vehicles run different controller set-ups (``comparison.csv``) and a
short text summary (``summary.txt``).

Computation is apart from plotting and file writing (python-control style):

* pure functions on arrays -- :func:`settling_time`, :func:`iae`, :func:`max_abs`,
  :func:`max_abs_after`, :func:`band_after`, :func:`window_start`, :func:`wrap_angle`,
  :func:`shift_back`;
* :func:`compute_metrics` ``(series, system, settings) -> list of row dicts`` (one row per vehicle
  and channel ``x y z theta psi``), :func:`vehicle_info`, :func:`comparison_rows`;
* :func:`compute_and_write` -- the hook the master calls after a successful run; returns the
  summary text.

Signals (``series`` is ``{'time': t, 'inst.var': values}``, the decimated record):

* **tracking error** e = measured − desired, from the signals that feed the controller's inputs
  ``x … psi`` and ``x_d … psi_d`` (plant and reference outputs, with the connection's gain and
  offset; yaw wrapped to (−π, π]); both are sampled at the row time. Fallback: the controller's
  own ``e_*`` output, or the plant against the vehicle's reference block.
* **controller outputs** (``e_* rho_* U_* Ud_hat_*``, the envelope counters): a controller
  with direct feedthrough samples its inputs at t and its outputs are read after
  ``doStep(t, h)``, so the row at time T holds the values of T − h·rate (docs/ARCHITECTURE.md).
  They are compared with signals of their own sample time.
  Envelope counters (SPEC §12.3): ``violations`` (strict exits only), ``margin_exits`` and
  ``rearms`` are the vehicle totals, on every channel row; ``channel_violations``,
  ``channel_margin_exits``, ``channel_rearms`` the channel's own counts (controller outputs
  ``violations_<c>`` ...; None for a controller without them).
* **τ**: the signals feeding the plant's ``tau_*`` inputs.
* **true disturbance**: the signals feeding the plant's ``dist_*`` inputs. They are the U_d the
  observer sees (η̈ = U + U_d) only when the controller's inverse knows the current (or there is
  none) and its nominal model equals the plant's coefficients; the table says which
  (``ud_source``). The residual Ud − Ûd compares Ûd_k with U_d(t_k) (as SPEC §11): the disturbance
  record is evaluated at the controller's sample time (second-order Taylor shift by h).

Missing signals (a third-party controller without diagnostics) are reported in the ``missing``
column and in the summary, never fatal.

Settings (:mod:`pppauv_cosim.defaults`, keys ``metrics.*``): ``tol_position`` [m] and
``tol_angle`` [rad] (0.01), ``after`` [s] (200; the last ``after_fraction`` = 25 % of the run when
it ends before), ``residual_after`` [s] (20; else the last ``residual_fraction`` = 50 %).
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..defaults import get_param, normalize

CHANNELS = ("x", "y", "z", "theta", "psi")
ANGLES = ("theta", "psi")
UNITS = {"x": "m", "y": "m", "z": "m", "theta": "rad", "psi": "rad"}
TAU = dict(zip(CHANNELS, ("tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N")))

METRICS_CSV = "metrics.csv"
METRICS_JSON = "metrics.json"
COMPARISON_CSV = "comparison.csv"
SUMMARY_TXT = "summary.txt"

#: columns of metrics.csv (the row dicts of compute_metrics carry exactly these keys)
COLUMNS = (
    "vehicle", "channel", "unit", "tol", "settling_time", "iae", "max_abs_e",
    "max_abs_e_after_settling", "after_t", "max_abs_e_after", "max_abs_w", "rho_final",
    "tau", "max_abs_tau", "max_abs_U", "int_U2", "violations", "rearms", "margin_exits",
    "channel_violations", "channel_margin_exits", "channel_rearms",
    "residual_lo", "residual_hi", "residual_rms", "residual_after_t", "residual_until_t",
    "sup_Ud_dot", "sup_Ud",
    "residual_band", "residual_band_after", "sup_Ud_dot_after", "sup_Ud_after", "inf_Ud",
    "inf_Ud_after", "residual_pred",
    "residual_pred_ratio", "residual_model", "sup_hold_dot", "ud_source",
    "error_source", "missing", "source",
    "slot_error_max", "slot_error_rms",     # SPEC §13.1, results.link_metrics (formation followers)
)
#: columns of metrics_windows.csv (metrics.windows: the metrics restricted to each window)
WINDOW_COLUMNS = ("window_start", "window_end", "vehicle", "channel", "settling_time", "iae",
                  "max_abs_e", "max_abs_e_after_settling", "max_abs_w", "max_abs_U", "int_U2",
                  "max_abs_tau", "residual_lo", "residual_hi", "residual_rms", "violations",
                  "margin_exits", "rearms", "channel_violations", "channel_margin_exits",
                  "channel_rearms")
METRICS_WINDOWS_CSV = "metrics_windows.csv"

# ----------------------------------------------------------------------------------------------
# pure functions


def _arr(x) -> np.ndarray:
    return np.asarray(x, dtype=float)


def wrap_angle(a):
    """Angle(s) wrapped to (−π, π] via atan2(sin a, cos a) [rad]."""
    a = _arr(a)
    return np.arctan2(np.sin(a), np.cos(a))


def settling_time(t, e, tol: float = 0.01) -> float:
    """The first sample time after which |e| < tol for all remaining samples (SPEC §11).

    ``t[0]`` if |e| < tol everywhere; ``inf`` if the last sample is not inside (never settles);
    ``nan`` for an empty series. A non-finite sample counts as outside.
    """
    t, e = _arr(t), _arr(e)
    if t.size == 0:
        return math.nan
    inside = np.abs(e) < tol          # NaN compares False: outside
    bad = np.flatnonzero(~inside)
    if bad.size == 0:
        return float(t[0])
    if bad[-1] == t.size - 1:
        return math.inf
    return float(t[bad[-1] + 1])


def iae(t, e) -> float:
    """Integral of |e| over t (trapezoidal rule) [unit·s]; 0 for fewer than two samples."""
    t, e = _arr(t), np.abs(_arr(e))
    if t.size < 2:
        return 0.0
    return float(np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(t)))


def max_abs(x) -> float:
    """max |x| (nan if empty; non-finite samples propagate)."""
    x = _arr(x)
    return float(np.max(np.abs(x))) if x.size else math.nan


def max_abs_after(t, x, t_after: float) -> float:
    """max |x| over the samples with t ≥ t_after (nan if there are none, e.g. t_after = inf)."""
    t, x = _arr(t), _arr(x)
    m = t >= t_after
    return float(np.max(np.abs(x[m]))) if np.any(m) else math.nan


def band_after(t, x, t_after: float) -> tuple[float, float]:
    """(min x, max x) over t ≥ t_after ((nan, nan) if there are no samples; NaN samples, e.g.
    a residual after :func:`ud_valid_until`, are left out)."""
    t, x = _arr(t), _arr(x)
    m = (t >= t_after) & ~np.isnan(x)
    if not np.any(m):
        return math.nan, math.nan
    return float(np.min(x[m])), float(np.max(x[m]))


def rms_after(t, x, t_after: float) -> float:
    """Root mean square of x over t ≥ t_after (nan if there are no samples; NaN left out)."""
    t, x = _arr(t), _arr(x)
    m = (t >= t_after) & ~np.isnan(x)
    return float(np.sqrt(np.mean(x[m] ** 2))) if np.any(m) else math.nan


def window_start(t0: float, t1: float, after: float, fraction: float) -> float:
    """Start of the "after" window of a run on [t0, t1]: t0 + after if that is before t1, else
    the last ``fraction`` of the run, t1 − fraction·(t1 − t0)."""
    if t0 + after < t1:
        return t0 + after
    return t1 - fraction * (t1 - t0)


def shift_back(t, y, dt: float) -> np.ndarray:
    """y(t − dt) from samples y(t), second-order Taylor with derivatives from ``np.gradient``
    (non-uniform t allowed). For a sampled smooth signal and dt ≪ the sample spacing this is far
    more accurate than linear interpolation (error ~ dt·Δ²·|y'''|/6)."""
    t, y = _arr(t), _arr(y)
    if dt == 0.0:
        return y.copy()
    if t.size < 3:
        return np.interp(t - dt, t, y)
    d1 = np.gradient(y, t, edge_order=2)
    d2 = np.gradient(d1, t, edge_order=2)
    return y - dt * d1 + 0.5 * dt * dt * d2


# ----------------------------------------------------------------------------------------------
# system helpers (duck-typed: work with pppauv_cosim.setup.system.System and small fakes)


def _instance(system, name):
    if name is None:
        return None
    return (getattr(system, "instances", None) or {}).get(name)


def _value(system, inst_name, var):
    inst = _instance(system, inst_name)
    if inst is None:
        return None
    try:
        return inst.value(var)
    except Exception:
        return None


def _source(system, inst, var):
    try:
        return system.source_of(inst, var)
    except Exception:
        return None


def output_lag(system, inst_name, var: str | None = None) -> float:
    """Sample-time offset [s] of an instance's recorded outputs: h·rate for an output with direct
    feedthrough (the controller samples at t, its outputs are read after doStep(t, h)), 0 for an
    output declared without (``dependencies=""``: states, functions of time)."""
    inst = _instance(system, inst_name)
    if inst is None:
        return 0.0
    fmu = getattr(inst, "fmu", None)
    nf = getattr(fmu, "no_feedthrough", set()) or set()
    if var is not None and var in nf:
        return 0.0
    if var is None and nf:
        try:
            outs = {o.name for o in fmu.outputs()}
        except Exception:
            outs = set()
        if outs and outs <= set(nf):
            return 0.0
    sim = getattr(system, "simulation", None)
    h = float(getattr(sim, "step", 0.0) or 0.0)
    return h * int(getattr(inst, "rate", 1) or 1)


def _fed(series, system, inst, var):
    """(values, label) of the signal feeding input ``inst.var`` (gain/offset applied); values is
    None when not connected or not recorded (label then names what is missing)."""
    c = _source(system, inst, var)
    if c is None:
        return None, None
    ref = getattr(c, "src_ref", None)
    y = series.get(ref)
    if y is None:
        return None, ref
    g, o = float(getattr(c, "gain", 1.0)), float(getattr(c, "offset", 0.0))
    y = _arr(y)
    return (y if (g == 1.0 and o == 0.0) else y * g + o), ref


def _settings(system) -> dict:
    """Results-layer settings of the scenario's [metrics] and [plots] sections, as full keys
    ("metrics.tol_position", "plots.dpi"); empty if the scenario has none."""
    sc = getattr(system, "scenario", None)
    out = {}
    for sec in ("metrics", "plots"):
        v = getattr(sc, sec, None)
        if isinstance(v, Mapping):
            out.update({(k if "." in k else f"{sec}.{k}"): x for k, x in v.items()})
    return out


def merged_settings(system, settings=None) -> dict:
    """The scenario's [metrics]/[plots] settings updated with ``settings`` (full keys)."""
    out = _settings(system)
    out.update(normalize(settings))
    return out


def _close(a, b, atol) -> bool:
    try:
        return abs(float(a) - float(b)) <= atol
    except (TypeError, ValueError):
        return False


def _angle_close(a, b, atol) -> bool:
    try:
        d = math.atan2(math.sin(float(a) - float(b)), math.cos(float(a) - float(b)))
    except (TypeError, ValueError):
        return False
    return abs(d) <= atol


def true_disturbance_status(system, vehicle, settings=None) -> tuple[bool, str]:
    """Whether the plant's ``dist_*`` inputs are the U_d the vehicle's observer sees, and why.

    True when the current is zero (and not connected) or the controller's inverse knows it
    (``current_known`` with the plant's speed and direction), and the controller's ``nom_*``
    coefficients equal the plant's (a controller without ``nom_*`` parameters is not checked).
    """
    atol = get_param("metrics", "current_atol", settings=settings)
    rtol = get_param("metrics", "nominal_rtol", settings=settings)
    plant, ctrl = vehicle.plant, vehicle.controller
    src = "dist_*"
    notes = []
    # current
    for var in ("current_speed", "current_direction"):
        c = _source(system, plant, var)
        if c is not None:
            return False, (f"unknown: {plant}.{var} is driven by {c.src_ref}; the current's effect "
                           "is part of Ud")
    speed = _value(system, plant, "current_speed") or 0.0
    direction = _value(system, plant, "current_direction") or 0.0
    if not _close(speed, 0.0, atol):
        known = bool(_value(system, ctrl, "current_known"))
        ns = _value(system, ctrl, "nom_current_speed")
        nd = _value(system, ctrl, "nom_current_direction")
        if not known:
            return False, (f"unknown: current {float(speed):g} m/s not known to the inverse "
                           f"(current_known = false); Ud includes its effect")
        if not (_close(ns, speed, atol) and _angle_close(nd, direction, atol)):
            return False, (f"unknown: the inverse assumes current {ns} m/s at {nd} rad, the plant "
                           f"has {float(speed):g} m/s at {float(direction):g} rad")
        notes.append("current known to the inverse")
    else:
        notes.append("no current")
    # nominal model
    inst = _instance(system, ctrl)
    noms = []
    if inst is not None:
        try:
            noms = [n[4:] for n in inst.fmu.variables if n.startswith("nom_")
                    and n not in ("nom_current_speed", "nom_current_direction")]
        except Exception:
            noms = []
    compared = 0
    for name in noms:
        pv = _value(system, plant, name)
        nv = _value(system, ctrl, "nom_" + name)
        if pv is None or nv is None:
            continue
        try:
            pv, nv = float(pv), float(nv)
        except (TypeError, ValueError):
            continue
        compared += 1
        if abs(pv - nv) > rtol * max(abs(pv), abs(nv), 1e-300):
            return False, (f"unknown: nominal model differs from the plant "
                           f"({ctrl}.nom_{name} = {nv:g}, {plant}.{name} = {pv:g})")
    if ctrl is not None and not compared:
        notes.append("nominal model not checked")
    return True, f"{src} ({', '.join(notes)})"


#: controller variables whose change by an event alters the inverse (what the observer sees)
_INVERSE_VARS = ("current_known", "inverse_model")
#: the controller's measured-state inputs (FMU-CONTRACT §2): an event on one changes what the
#: observer sees; one on a reference input (x_d, ...) does not
_MEASURED = ("x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r")


def ud_valid_until(system, vehicle) -> tuple[float | None, str | None]:
    """(t [s], reason) from which the plant's ``dist_*`` stop being the U_d the observer sees:
    the first scenario event acting on the vehicle's plant (current, τ scale, coefficients,
    ...) or on its controller's measured-state inputs, ``nom_*`` or
    ``current_known``/``inverse_model``; (None, None) without such an event. The residual band
    is taken over controller times before t (the event's own macro step excluded)."""
    sim = getattr(system, "simulation", None)
    best = (None, None)
    for e in getattr(system, "events", None) or []:
        inst, var = getattr(e, "instance", None), getattr(e, "var", None)
        name = getattr(var, "name", "")
        hit = inst == vehicle.plant or (
            inst == vehicle.controller and inst is not None
            and ((getattr(var, "causality", "") == "input" and name in _MEASURED)
                 or name.startswith("nom_") or name in _INVERSE_VARS))
        if not hit or sim is None:
            continue
        t = float(sim.start) + int(e.step) * float(sim.step)
        if best[0] is None or t < best[0]:
            best = (t, f"events[{e.index}] {e.action} {inst}.{name} at t = {t:g} s")
    return best


def vehicle_info(system, vehicle, series=None, settings=None) -> dict:
    """Per-vehicle facts: instance names, law/observer, counters, whether Ud is known."""
    ctrl = vehicle.controller
    info = {"vehicle": vehicle.name, "plant": vehicle.plant, "controller": ctrl,
            "reference": vehicle.reference, "disturbance": vehicle.disturbance,
            "model": getattr(_instance(system, ctrl), "model_name", None)}
    for p in ("law", "observer", "pp_variant", "compensate", "current_known"):
        v = _value(system, ctrl, p)
        info[p] = v if not isinstance(v, bytes) else v.decode()
    known, why = true_disturbance_status(system, vehicle, settings)
    until, until_why = ud_valid_until(system, vehicle)
    if known and until is not None:
        why += f"; until {until_why}"
    info["ud_known"], info["ud_source"] = known, why
    info["ud_until"] = until if known else None
    # vehicle totals (violations = strict exits only, SPEC §12.3) and, as channel_<counter>, the
    # per-channel counts of the controller outputs <counter>_<channel> (None when absent)
    for k in ("violations", "rearms", "margin_exits"):
        info[k] = _last_int(series, ctrl, k)
        info[f"channel_{k}"] = {c: _last_int(series, ctrl, f"{k}_{c}") for c in CHANNELS}
    return info


def _last_int(series, ctrl, name):
    y = series.get(f"{ctrl}.{name}") if (series is not None and ctrl) else None
    return int(round(float(np.asarray(y)[-1]))) if y is not None and len(y) else None


# ----------------------------------------------------------------------------------------------
# metrics


def _fmt_missing(items):
    return ";".join(dict.fromkeys(i for i in items if i))


def _max_abs_w(e, rho):
    """max |e/ρ| over the samples with ρ > 0 (the initial row of a controller holds ρ = 0)."""
    if e is None or rho is None:
        return None
    m = rho > 0
    return max_abs(e[m] / rho[m]) if np.any(m) else None


def vehicle_signals(series: Mapping[str, Any], system, vehicle, settings=None) -> dict:
    """The signals of one vehicle, on their own time bases (shared by metrics and plots).

    Returns ``{"t": row times, "tc": sample times of the controller's outputs, "info":
    vehicle_info(...), "channels": {c: {...}}}`` where each channel holds (None if absent):
    ``meas``/``des`` (measured and desired, on t), ``e`` (tracking error on ``e_t``),
    ``err_src``, ``e_ctrl``/``rho``/``U``/``Ud_hat`` (controller outputs, on tc), ``tau`` (on tc),
    ``Ud`` (the plant's dist_* evaluated at tc), ``residual`` (Ud − Ûd on tc, only when the true
    disturbance is known), ``ud_source`` and ``missing`` (list of absent signals).
    """
    t = _arr(series.get("time", ()))
    info = vehicle_info(system, vehicle, series, settings)
    ctrl, plant = vehicle.controller, vehicle.plant
    lag = output_lag(system, ctrl) if ctrl else 0.0
    tc = t - lag
    out = {"t": t, "tc": tc, "info": info, "lag": lag, "channels": {}}
    for c in CHANNELS:
        missing: list = []
        meas, mref = _fed(series, system, ctrl, c) if ctrl else (None, None)
        des, dref = _fed(series, system, ctrl, f"{c}_d") if ctrl else (None, None)
        if meas is None and plant is not None and f"{plant}.{c}" in series:
            meas, mref = _arr(series[f"{plant}.{c}"]), f"{plant}.{c}"
        if des is None and vehicle.reference is not None and f"{vehicle.reference}.{c}_d" in series:
            des, dref = _arr(series[f"{vehicle.reference}.{c}_d"]), f"{vehicle.reference}.{c}_d"

        def ctrl_sig(name, required=True):
            key = f"{ctrl}.{name}" if ctrl else None
            if key and key in series:
                return _arr(series[key])
            if required:
                missing.append(key or f"(no controller).{name}")
            return None

        e_ctrl = ctrl_sig(f"e_{c}", required=False)
        e_t = t
        if meas is not None and des is not None:
            e = meas - des
            if c == "psi":
                e = wrap_angle(e)
            err_src = f"{mref} - {dref}"
        elif e_ctrl is not None:
            e, e_t, err_src = e_ctrl, tc, f"{ctrl}.e_{c}"
        else:
            e, err_src = None, None
            missing.append(f"tracking error of {c} ({mref or str(plant) + '.' + c} / "
                           f"{dref or str(vehicle.reference) + '.' + c + '_d'})")
        rho = ctrl_sig(f"rho_{c}")
        U = ctrl_sig(f"U_{c}")
        Ud_hat = ctrl_sig(f"Ud_hat_{c}")
        tau, tref = _fed(series, system, plant, TAU[c])
        if tau is None:
            missing.append(tref or f"{plant}.{TAU[c]} (not connected)")
        if info["violations"] is None:
            missing.append(f"{ctrl}.violations" if ctrl else None)
        if info["rearms"] is None:
            missing.append(f"{ctrl}.rearms" if ctrl else None)
        Ud_raw, uref = _fed(series, system, plant, f"dist_{c}")
        Ud = residual = None
        ud_source = info["ud_source"]
        if Ud_raw is None and uref is None and plant is not None:
            # not connected: the plant holds the input's start value (0 unless set)
            start = _value(system, plant, f"dist_{c}")
            try:
                Ud_raw = np.full(t.shape, float(start or 0.0))
            except (TypeError, ValueError):
                Ud_raw = None
            if Ud_raw is not None and Ud_hat is not None and info["ud_known"]:
                ud_source = info["ud_source"].replace("dist_*", "constant dist_* start value", 1)
        if Ud_raw is not None:
            src = _source(system, plant, f"dist_{c}")
            dlag = (output_lag(system, src.src, src.src_var.name)
                    if src is not None and hasattr(src, "src_var") else lag)
            Ud = shift_back(t, Ud_raw, lag - dlag) if lag != dlag else Ud_raw
        elif uref:
            missing.append(uref)
        if Ud_hat is None:
            ud_source = "unknown: no Ud_hat output"
        elif Ud is None:
            ud_source = "unknown: no recorded dist_* feeding the plant"
        elif info["ud_known"]:
            residual = Ud - Ud_hat
            if info["ud_until"] is not None:       # an event changed what the observer sees
                h = float(getattr(getattr(system, "simulation", None), "step", 0.0) or 0.0)
                residual = np.where(tc < info["ud_until"] - 0.5 * h, residual, np.nan)
        out["channels"][c] = {"meas": meas, "des": des, "e": e, "e_t": e_t, "err_src": err_src,
                              "e_ctrl": e_ctrl, "rho": rho, "U": U, "Ud_hat": Ud_hat, "tau": tau,
                              "Ud": Ud, "residual": residual, "ud_source": ud_source,
                              "missing": missing}
    return out


def compute_metrics(series: Mapping[str, Any], system, settings: Mapping | None = None) -> list:
    """One row dict per vehicle and channel (keys :data:`COLUMNS`).

    ``settings``: overrides of the ``metrics.*`` defaults (short or full keys). Values that cannot
    be computed are None (the ``missing`` column names the absent signals).
    """
    settings = merged_settings(system, settings)
    t = _arr(series.get("time", ()))
    if t.size == 0:
        return []
    t0, t1 = float(t[0]), float(t[-1])
    tol_p = float(get_param("metrics", "tol_position", settings=settings))
    tol_a = float(get_param("metrics", "tol_angle", settings=settings))
    t_after = window_start(t0, t1, float(get_param("metrics", "after", settings=settings)),
                           float(get_param("metrics", "after_fraction", settings=settings)))
    t_res = window_start(t0, t1, float(get_param("metrics", "residual_after", settings=settings)),
                         float(get_param("metrics", "residual_fraction", settings=settings)))
    rows = []
    for v in getattr(system, "vehicles", []) or []:
        sig = vehicle_signals(series, system, v, settings)
        info, tc = sig["info"], sig["tc"]
        for c in CHANNELS:
            ch = sig["channels"][c]
            tol = tol_a if c in ANGLES else tol_p
            e, e_t, rho = ch["e"], ch["e_t"], ch["rho"]
            r = ch["residual"]
            st = settling_time(e_t, e, tol) if e is not None else None
            rows.append({
                "vehicle": v.name, "channel": c, "unit": UNITS[c], "tol": tol,
                "settling_time": st,
                "iae": iae(e_t, e) if e is not None else None,
                "max_abs_e": max_abs(e) if e is not None else None,
                "max_abs_e_after_settling": (max_abs_after(e_t, e, st)
                                             if e is not None and math.isfinite(st) else None),
                "after_t": t_after,
                "max_abs_e_after": max_abs_after(e_t, e, t_after) if e is not None else None,
                "max_abs_w": _max_abs_w(ch["e_ctrl"], rho),
                "rho_final": float(rho[-1]) if rho is not None else None,
                "tau": TAU[c],
                "max_abs_tau": max_abs(ch["tau"]) if ch["tau"] is not None else None,
                "max_abs_U": max_abs(ch["U"]) if ch["U"] is not None else None,
                "int_U2": None,                    # online only (U held over every step)
                "violations": info["violations"], "rearms": info["rearms"],
                "margin_exits": info["margin_exits"],
                "channel_violations": info["channel_violations"][c],
                "channel_margin_exits": info["channel_margin_exits"][c],
                "channel_rearms": info["channel_rearms"][c],
                "residual_lo": band_after(tc, r, t_res)[0] if r is not None else None,
                "residual_hi": band_after(tc, r, t_res)[1] if r is not None else None,
                "residual_rms": rms_after(tc, r, t_res) if r is not None else None,
                "residual_after_t": t_res if r is not None else None,
                "residual_until_t": info["ud_until"] if r is not None else None,
                "sup_Ud_dot": None, "sup_Ud": None, "residual_band": None,
                "residual_band_after": None, "sup_Ud_dot_after": None, "sup_Ud_after": None,
                "inf_Ud": None, "inf_Ud_after": None,
                "residual_pred": None,
                "residual_pred_ratio": None, "residual_model": None, "sup_hold_dot": None,
                "source": "recorded samples",
                "ud_source": ch["ud_source"], "error_source": ch["err_src"],
                "missing": _fmt_missing(ch["missing"]),
                "slot_error_max": None, "slot_error_rms": None,   # filled by link_metrics
            })
    return rows


# ----------------------------------------------------------------------------------------------
# comparison


def _controller_params(system, ctrl) -> dict:
    inst = _instance(system, ctrl)
    out = {}
    for s in getattr(inst, "parameters", []) or []:
        try:
            out[s.var.name] = s.value
        except AttributeError:
            continue
    return out


def varied_parameters(system) -> list:
    """Controller parameters whose values differ between the vehicles (set in the scenario on
    at least one controller; the others' effective values are compared). Empty for fewer than
    two vehicles with controllers."""
    vs = [v for v in getattr(system, "vehicles", []) or [] if v.controller]
    if len(vs) < 2:
        return []
    names = []
    for v in vs:
        for k in _controller_params(system, v.controller):
            if k not in names:
                names.append(k)
    varied = []
    for k in names:
        vals = [_value(system, v.controller, k) for v in vs]
        if any(x != vals[0] for x in vals[1:]):
            varied.append(k)
    return varied


def comparison_rows(rows: list, system, settings=None) -> list:
    """One row per vehicle when the vehicles' controllers differ (see :func:`varied_parameters`):
    label, law, observer, then per channel settling time, max|e| after, IAE, max|U|, max|τ| and
    the residual band; violations, rearms, ud_source. Empty list otherwise."""
    varied = varied_parameters(system)
    if not varied:
        return []
    keys = [k for k in get_param("metrics", "label_keys", settings=settings) if k in varied]
    keys = keys or varied[:3]
    by_v: dict = {}
    for r in rows:
        by_v.setdefault(r["vehicle"], {})[r["channel"]] = r
    out = []
    for v in system.vehicles:
        if not v.controller or v.name not in by_v:
            continue
        ch = by_v[v.name]
        info = vehicle_info(system, v, None, settings)
        label = ", ".join(f"{k}={_value(system, v.controller, k)}" for k in keys)
        row = {"vehicle": v.name, "label": label, "law": info["law"], "observer": info["observer"],
               "varied": ";".join(f"{k}={_value(system, v.controller, k)}" for k in varied)}
        for metric in ("settling_time", "max_abs_e_after", "iae", "max_abs_U", "max_abs_tau",
                       "residual_lo", "residual_hi", "residual_rms"):
            for c in CHANNELS:
                row[f"{metric}_{c}"] = ch.get(c, {}).get(metric)
        first = next(iter(ch.values()))
        row["after_t"] = first["after_t"]
        row["residual_after_t"] = first["residual_after_t"]
        row["violations"] = first["violations"]
        row["margin_exits"] = first.get("margin_exits")
        row["rearms"] = first["rearms"]
        row["ud_source"] = first["ud_source"]
        out.append(row)
    return out


# ----------------------------------------------------------------------------------------------
# output


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.6g}"
    return str(v)


def write_csv(path, rows: list, columns=None) -> Path:
    path = Path(path)
    columns = list(columns or (rows[0].keys() if rows else COLUMNS))
    with open(path, "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(columns)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in columns])
    return path


def _n(v, digits=3) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "never"
        return f"{v:.{digits}g}"
    return str(v)


def _table(header: list, body: list) -> list:
    widths = [max(len(str(x)) for x in col) for col in zip(header, *body)]
    out = ["  ".join(f"{h:<{w}}" if k == 0 else f"{h:>{w}}" for k, (h, w) in
                     enumerate(zip(header, widths)))]
    for r in body:
        out.append("  ".join(f"{x:<{w}}" if k == 0 else f"{x:>{w}}" for k, (x, w) in
                             enumerate(zip(r, widths))))
    return out


def _declined(row) -> bool:
    """The floor model declined this channel's prediction (``residual_model`` says why)."""
    return str(row.get("residual_model") or "").startswith("cannot predict")


def summary_text(rows: list, comparison: list, system, settings=None) -> str:
    """Short human-readable summary of :func:`compute_metrics` rows: per vehicle the settling
    times, max|e| in the "after" window, max|U|, the envelope counters and the observer residual
    band (max |Ud − Ûd| per channel) where the true disturbance is known."""
    if not rows:
        return "metrics: no vehicles (nothing to measure)\n"
    r0 = rows[0]
    tol_p = get_param("metrics", "tol_position", settings=settings)
    tol_a = get_param("metrics", "tol_angle", settings=settings)
    by_v: dict = {}
    for r in rows:
        by_v.setdefault(r["vehicle"], {})[r["channel"]] = r
    lines = [f"metrics per channel [x y z theta psi]: t_settle = time to stay within "
             f"{tol_p:g} m / {tol_a:g} rad; max|e| over t >= {r0['after_t']:.6g} s"]
    label = {c["vehicle"]: c["label"] for c in comparison or []}
    header = ["vehicle", "t_settle [s]", "max|e| after", "max|U|", "viol", "exits", "rearm"]
    body = []
    for name, ch in by_v.items():
        rs = [ch[c] for c in CHANNELS if c in ch]
        body.append([name + (f" ({label[name]})" if name in label else ""),
                     " ".join(f"{_n(r['settling_time'], 4):>5}" for r in rs),
                     " ".join(f"{_n(r['max_abs_e_after'], 2):>7}" for r in rs),
                     " ".join(f"{_n(r['max_abs_U'], 3):>4}" for r in rs),
                     _n(rs[0]["violations"]), _n(rs[0].get("margin_exits")),
                     _n(rs[0]["rearms"])])
    lines += _table(header, body)
    lines[0] += (" (exact at every macro step)" if r0.get("source", "").startswith("online")
                 else " (from the recorded samples)")
    # SPEC §12.3: strict violations, margin exits and re-arms per channel, when any occurred
    for name, ch in by_v.items():
        rs = [ch[c] for c in CHANNELS if c in ch]
        if any((r.get(f"channel_{k}") or 0) for r in rs for k in ("violations", "margin_exits",
                                                                   "rearms")):
            lines.append(f"  {name}: per channel [x y z theta psi]: violations (strict) "
                         + " ".join(_n(r.get("channel_violations")) for r in rs)
                         + "; margin exits " + " ".join(_n(r.get("channel_margin_exits")) for r in rs)
                         + "; re-arms " + " ".join(_n(r.get("channel_rearms")) for r in rs))
    band = [(n, [ch[c] for c in CHANNELS if c in ch]) for n, ch in by_v.items()]
    known = [(n, rs) for n, rs in band if rs[0]["residual_lo"] is not None]
    if known:
        lines.append(f"observer residual Ud - Ud_hat over t >= "
                     f"{known[0][1][0]['residual_after_t']:.6g} s, [min, max] per channel:")
        body = [[n, " ".join(f"{'[' + _n(r['residual_lo'], 2) + ', ' + _n(r['residual_hi'], 2) + ']':>20}"
                             for r in rs), rs[0]["ud_source"]] for n, rs in known]
        lines += ["  " + x for x in _table(["vehicle", "band", "true Ud"], body)]
        pred = [(n, rs) for n, rs in known if any(r.get("residual_pred") is not None
                                                   or _declined(r) for r in rs)]
        if pred:
            lines.append("  predicted half-band (floor model, SPEC §12.1) and (measured/predicted, "
                         f"t >= {r0['after_t']:.6g} s):")
            for n, rs in pred:
                ok = [r for r in rs if not _declined(r)]
                lines.append(f"  {n:<12} " + " ".join(
                    f"{'n/a':>8} {'':7}" if _declined(r) else
                    f"{_n(r.get('residual_pred'), 2):>8} ({_n(r.get('residual_pred_ratio'), 3)})"
                    for r in rs) + (f"  [{ok[0].get('residual_model')}]" if ok else ""))
                for r in rs:
                    if _declined(r):
                        lines.append(f"    {r['channel']}: {r['residual_model']}")
    for n, rs in band:
        if rs[0]["residual_lo"] is None:
            lines.append(f"  {n}: no residual band ({rs[0]['ud_source']})")
    miss = {}
    for n, rs in band:
        for r in rs:
            for m in (r["missing"] or "").split(";"):
                if m:
                    miss.setdefault(n, []).append(m)
    for n, ms in miss.items():
        ms = list(dict.fromkeys(ms))
        lines.append(f"  {n}: missing signals: {', '.join(ms[:8])}" + (" ..." if len(ms) > 8 else ""))
    if comparison:
        lines.append(f"comparison table: {COMPARISON_CSV} (varied: "
                     f"{', '.join(varied_parameters(system))})")
    return "\n".join(lines) + "\n"


def compute_and_write(run_dir, series, system, settings: Mapping | None = None,
                      echo: bool = False) -> str:
    """Hook of the master (after a successful run): write metrics.csv, metrics.json,
    comparison.csv (when the vehicles' controllers differ) and summary.txt into ``run_dir``.
    Returns the summary text (printed too with ``echo``)."""
    from .recording import write_json_atomic

    run_dir = Path(run_dir)
    settings = merged_settings(system, settings)
    rows = compute_metrics(series, system, settings)
    windows = apply_online(rows, system)
    apply_band_prediction(rows, system)
    comp = comparison_rows(rows, system, settings)
    from . import link_metrics
    link_lines, link_doc = link_metrics.apply(run_dir, rows, series, system)
    write_csv(run_dir / METRICS_CSV, rows, COLUMNS)
    if windows is not None:
        write_csv(run_dir / METRICS_WINDOWS_CSV, windows, WINDOW_COLUMNS)
    if comp:
        write_csv(run_dir / COMPARISON_CSV, comp)
    resolved = {k: get_param("metrics", k, settings=settings)
                for k in ("tol_position", "tol_angle", "after", "after_fraction",
                          "residual_after", "residual_fraction")}
    vehicles = [vehicle_info(system, v, series, settings)
                for v in getattr(system, "vehicles", []) or []]
    resolved["windows"] = get_param("metrics", "windows", settings=settings)
    resolved["source"] = rows[0]["source"] if rows else None
    online = getattr(system, "online_metrics", None)
    resolved["online_error"] = getattr(online, "error", None)
    if online is not None and getattr(online, "ok", False):   # counters at the run's end
        for info in vehicles:
            for r in rows:
                if r["vehicle"] == info["vehicle"]:
                    for k in ("violations", "rearms", "margin_exits"):
                        info[k] = r[k]
                        info[f"channel_{k}"][r["channel"]] = r[f"channel_{k}"]
    doc = {"settings": resolved, "vehicles": vehicles, "rows": rows,
           "windows": windows,
           "comparison": comp or None, "varied_parameters": varied_parameters(system),
           "formation_link": link_doc,
           "files": {"metrics": METRICS_CSV, "comparison": COMPARISON_CSV if comp else None,
                     "windows": METRICS_WINDOWS_CSV if windows is not None else None,
                     "summary": SUMMARY_TXT}}
    write_json_atomic(run_dir / METRICS_JSON, doc)
    text = summary_text(rows, comp, system, settings) + "".join(x + "\n" for x in link_lines)
    (run_dir / SUMMARY_TXT).write_text(text, encoding="utf-8")
    if echo:
        print(text, end="")
    return text


def apply_online(rows: list, system) -> list | None:
    """Replace the sample-based values of ``rows`` by those of the run's
    :class:`~pppauv_cosim.results.online_metrics.OnlineMetrics` (``system.online_metrics``,
    computed at every macro step) where it has them; sets ``source`` to "online (every macro
    step)" or "recorded samples". Returns the window rows (None without windows)."""
    ob = getattr(system, "online_metrics", None)
    if ob is None or not getattr(ob, "ok", False) or getattr(ob, "finished", None) != "ok":
        for r in rows:
            r["source"] = "recorded samples"
        return None
    by = {(r["vehicle"], r["channel"]): r for r in ob.rows()}
    for r in rows:
        o = by.get((r["vehicle"], r["channel"]))
        if o is None:
            r["source"] = "recorded samples"
            continue
        for k in tuple(ob.columns) + ("max_abs_e_after", "after_t"):
            if k in o and (o[k] is not None or k in ("residual_lo", "residual_hi",
                                                     "residual_rms")):
                if k.startswith("residual") and r.get("residual_lo") is None:
                    continue        # the true Ud is not known: no band (ud_source says why)
                r[k] = o[k]
        if r.get("residual_lo") is None:
            for k in ("sup_Ud_dot", "sup_Ud", "residual_band_after", "sup_Ud_dot_after",
                      "sup_Ud_after", "inf_Ud", "inf_Ud_after"):
                r[k] = None
        r["source"] = "online (every macro step)"
    return ob.window_rows() if ob.windows else None


def apply_band_prediction(rows: list, system) -> None:
    """Add the measured residual half-band ``residual_band`` = max(|lo|, |hi|) (t ≥
    residual_after_t) and the floor model's prediction ``residual_pred`` (SPEC §12.1,
    :mod:`pppauv_cosim.floor_model`) for the steady state: evaluated with sup|U̇d|, sup|Ud|
    measured over the "after" window (t ≥ after_t; online metrics) and compared with the band
    of that window, ``residual_pred_ratio`` = residual_band_after / residual_pred (a law still in
    its transient after residual_after_t -- NTSMC settles in 90-150 s -- adds the τ-held start-up
    residual to ``residual_band``, README 'Deviations'). Without online metrics: the t ≥
    residual_after_t values."""
    from .. import floor_model

    ob = getattr(system, "online_metrics", None)
    hold = {}                  # vehicle -> (samples, Ṁ) of the τ-hold term, or None

    failed = {}

    def hold_of(vehicle, channel, t_from):
        if vehicle not in hold:
            try:
                smp = (ob.hold_samples(vehicle) if ob is not None
                       and hasattr(ob, "hold_samples") else None)
                md = floor_model.hold_rates(system, vehicle, smp) if smp is not None else None
                ms = (floor_model.hold_rates(system, vehicle, smp, "tau_mean")
                      if md is not None else None)
            except Exception as exc:      # the lag-only prediction then, never a lost metrics.csv
                failed[vehicle] = f"{type(exc).__name__}: {exc}"
                smp = md = ms = None
            hold[vehicle] = (smp, md, ms) if md is not None else None
        if hold[vehicle] is None:
            return None, None, None, None
        smp, md, ms = hold[vehicle]
        j = CHANNELS.index(channel)
        m = smp["tc"] >= t_from
        if not np.any(m):
            return None, None, None, None
        mj = md[m, j]
        sup = float(np.nanmax(np.abs(mj))) if np.any(np.isfinite(mj)) else None
        lo, hi = smp["ud_dot_lo"][m, j], smp["ud_dot_hi"][m, j]
        return (lo, hi, mj), sup, smp["ud"][m, j], (lo, hi, ms[m, j])

    for r in rows:
        r.setdefault("sup_Ud_dot", None)
        lo, hi = r.get("residual_lo"), r.get("residual_hi")
        r["residual_band"] = (max(abs(lo), abs(hi)) if lo is not None and hi is not None
                              and math.isfinite(lo) and math.isfinite(hi) else None)
        steady = r.get("residual_band_after") is not None and r.get("sup_Ud_dot_after")
        udd = r.get("sup_Ud_dot_after") if steady else r.get("sup_Ud_dot")
        udm = r.get("sup_Ud_after") if steady else r.get("sup_Ud")
        udn = r.get("inf_Ud_after") if steady else r.get("inf_Ud")
        band = r.get("residual_band_after") if steady else r["residual_band"]
        t_from = r.get("after_t") if steady else r.get("residual_after_t")
        hs, r["sup_hold_dot"], ud, slow = (hold_of(r["vehicle"], r["channel"], t_from)
                                           if udd is not None and t_from is not None
                                           else (None, None, None, None))
        pred, model = floor_model.predicted_band(system, r["vehicle"], r["channel"], udd, udm,
                                                 hold=hs, ud_min=udn, ud=ud, hold_slow=slow)
        if r["vehicle"] in failed and model:
            model += f" (tau-hold term failed: {failed[r['vehicle']]})"
        r["residual_pred"], r["residual_model"] = pred, model
        r["residual_pred_ratio"] = (band / pred if pred and band is not None else None)


def load_metrics(run_dir) -> dict:
    """metrics.json of a run folder (tests, tools)."""
    with open(Path(run_dir) / METRICS_JSON, encoding="utf-8") as fh:
        return json.load(fh)
