"""Actuator saturation of a finished run: how long each controller's τ sat at its limits.

    python -m pppauv_cosim.results.saturation RUN_DIR

For every vehicle (``metadata.json``: vehicles; limits ``tau_*_max`` of its controller from the
resolved scenario, else the FMU default 1e9 = none) and channel X Y Z M N: the share of recorded
samples with |τ_i| at its limit, the first and last such time [s]; and the share of samples with
any channel saturated. Samples are the recorded ones (``output_interval``), so a saturation
shorter than one interval can be missed. SPEC §1 (saturation, observer input consistency).

May import: the standard library, numpy, results.recording.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from .recording import read_timeseries

TAU = ("tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N")
NO_LIMIT = 1.0e9


def saturation(run_dir) -> dict:
    """{vehicle: {"any": share, "channels": {tau_X: {"share", "first", "last", "limit"}}}}."""
    import numpy as np

    run_dir = Path(run_dir)
    meta = json.loads((run_dir / "metadata.json").read_text(encoding="utf-8"))
    inst = (meta.get("resolved_scenario") or {}).get("instances", {})
    series = read_timeseries(run_dir / "timeseries.csv")
    t = series["time"]
    out = {}
    for v in meta.get("vehicles", []):
        ctrl = v.get("controller")
        params = (inst.get(ctrl) or {}).get("parameters", {})
        chans, anysat = {}, np.zeros(t.shape, bool)
        for n in TAU:
            lim = float(params.get(f"{n}_max", NO_LIMIT))
            tau = series.get(f"{ctrl}.{n}")
            if tau is None or lim >= NO_LIMIT:
                continue
            sat = np.abs(tau) >= lim * (1.0 - 1e-12)
            anysat |= sat
            chans[n] = {"limit": lim, "share": float(sat.mean()),
                        "first": float(t[sat][0]) if sat.any() else None,
                        "last": float(t[sat][-1]) if sat.any() else None}
        out[v["name"]] = {"any": float(anysat.mean()) if chans else 0.0, "channels": chans,
                          "t_end": float(t[-1]) if t.size else 0.0}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run_dir", type=Path)
    a = ap.parse_args(argv)
    res = saturation(a.run_dir)
    for v, r in res.items():
        parts = []
        for n, c in r["channels"].items():
            span = "" if c["first"] is None else f" ({c['first']:g}..{c['last']:g} s)"
            parts.append(f"{n} {c['share']:.1%}{span}")
        print(f"{v}: any channel saturated {r['any']:.1%} of {r['t_end']:g} s; " + "; ".join(parts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
