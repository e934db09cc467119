"""Defaults of the results layer (metrics and plots), one table, python-control style.

Keys are ``"module.name"``; :data:`defaults` holds the shipped values and
:func:`get_param` resolves a value from (1) an explicit argument, (2) a settings mapping (keys
``"metrics.tol_position"`` or the short ``"tol_position"``), (3) this table::

    from pppauv_cosim import defaults
    defaults.defaults["metrics.tol_position"] = 0.05      # process-wide
    compute_metrics(series, system, {"tol_position": 0.05})  # one call
"""
from __future__ import annotations

import copy
import math
from typing import Any, Mapping

#: the shipped values (never edited at run time; :data:`defaults` is the live copy)
_SHIPPED: dict[str, Any] = {
    # tolerance of the settling time: |e| < tol for all remaining samples (SPEC §11)
    "metrics.tol_position": 0.01,       # m, channels x y z
    "metrics.tol_angle": 0.01,          # rad, channels theta psi
    # "max |e| after": window t >= start + after, or the last after_fraction of the run when the
    # run ends before start + after (SPEC §11 uses 200 s of a 300 s run)
    "metrics.after": 200.0,             # s
    "metrics.after_fraction": 0.25,
    # observer residual band Ud - Ud_hat: window t >= start + residual_after, or the last
    # residual_fraction of the run when it is shorter (SPEC §11 takes the band over t >= 20 s)
    "metrics.residual_after": 20.0,     # s
    "metrics.residual_fraction": 0.5,
    # grid of the tau-hold term of the band prediction (floor_model.hold_rates; the plant's state
    # is sampled every hold_grid seconds of the residual window, whatever output_interval is)
    "metrics.hold_grid": 0.2,           # s
    # current / nominal-model comparison (is dist_* the true Ud?)
    "metrics.current_atol": 1e-9,       # m/s and rad
    "metrics.nominal_rtol": 1e-9,       # relative, nom_* against the plant's coefficient
    # comparison parameters shown first in the label of a comparison row
    "metrics.label_keys": ("law", "observer", "pp_variant", "compensate"),
    # metrics computed at every macro step by an observer of the master (results.online_metrics),
    # independent of simulation.output_interval; false: from the recorded samples only
    "metrics.online": True,
    # extra row sets over time windows [[t0, t1], ...] [s] (metrics_windows.csv)
    "metrics.windows": None,
    # plots
    "plots.enabled": True,              # false (CLI --no-plots): metrics and report, no figures
    "plots.dpi": 100,
    "plots.max_vehicles": 12,           # per-vehicle figures for at most this many vehicles
    "plots.detail_followers": 2,        # formation: per-vehicle figures for the leader and the
                                        # followers with the largest max|e| after the window
    "plots.workers": 2,                 # processes drawing the figures (fork; 1 = this one)
    "plots.max_points": 6000,           # points per line (min/max-preserving decimation above)
    "plots.tail_after": None,           # None = same window as metrics.after
    "plots.zoom": 30.0,                 # s: the zoom on the transient in errors_<vehicle>.png
    "plots.animate": False,             # formation.gif (CLI --animate)
    "plots.animation_format": "gif",    # gif (Pillow) or mp4 (ffmpeg on PATH)
}

defaults: dict[str, Any] = copy.deepcopy(_SHIPPED)


def reset_defaults() -> None:
    """Restore the shipped values."""
    defaults.clear()
    defaults.update(copy.deepcopy(_SHIPPED))


def get_param(module: str, name: str, value: Any = None,
              settings: Mapping[str, Any] | None = None) -> Any:
    """``value`` if not None, else ``settings["module.name"]`` or ``settings["name"]``, else
    ``defaults["module.name"]`` (KeyError if the key is unknown)."""
    key = f"{module}.{name}"
    if key not in defaults:
        raise KeyError(f"unknown setting {key!r}; known: {', '.join(sorted(defaults))}")
    if value is not None:
        return value
    if settings:
        if key in settings and settings[key] is not None:
            return settings[key]
        if name in settings and settings[name] is not None:
            return settings[name]
    return defaults[key]


def normalize(settings: Mapping[str, Any] | None, modules=("metrics", "plots")) -> dict:
    """Settings with full keys: a short key becomes "module.key" for the first module of
    ``modules`` that has it (unknown short keys are kept as they are)."""
    out = {}
    for k, v in (settings or {}).items():
        if "." not in k:
            for m in modules:
                if f"{m}.{k}" in defaults:
                    k = f"{m}.{k}"
                    break
        out[k] = v
    return out


def check_settings(settings: Mapping[str, Any] | None, module: str) -> list[str]:
    """Names in ``settings`` that are not settings of ``module`` (for a warning)."""
    bad = []
    for k in settings or {}:
        full = k if "." in k else f"{module}.{k}"
        if full not in defaults:
            bad.append(k)
    return bad


def check_windows(value) -> str | None:
    """None if ``value`` is a valid ``metrics.windows`` (checked at setup, used by
    results.online_metrics) (a list of [t0, t1] pairs of finite
    numbers with t0 < t1), else the problem as text (for a one-line scenario error)."""
    if value is None:
        return None
    if not isinstance(value, (list, tuple)):
        return f"expected a list of [t0, t1] pairs in s, got {value!r}"
    for i, w in enumerate(value):
        if (not isinstance(w, (list, tuple)) or len(w) != 2
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in w)):
            return f"window {i} = {w!r} is not a pair [t0, t1] of numbers (s)"
        a, b = float(w[0]), float(w[1])
        if not (math.isfinite(a) and math.isfinite(b)):
            return f"window {i} = {w!r} is not finite"
        if not a < b:
            return f"window {i} = {w!r} needs t0 < t1"
    return None
