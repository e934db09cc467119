"""The sampled-data effect as a named setting: metrics against the macro step h and their
continuous limit (docs/fidelity.md, "Step convergence").

    python -m pppauv_cosim.campaigns.convergence SCENARIO [--steps 0.01 0.005 0.002]
        [--metrics settling_time max_abs_e_after max_abs_U] [--out DIR] [--set KEY=VALUE ...]

Runs SCENARIO once per step h (``simulation.step``; every other setting as in the file, so ρ∞
stays what the file sets) and prints, per vehicle and metric, the five channels' values per h
and their limit h → 0: the value v0 of v(h) = v0 + a·h + b·h² through the three finest steps
(with two steps, v0 + a·h); "≈0" where a positive metric's limit is below 5 % of its value at
the finest step (it vanishes with h). τ and U_d are held over each step in the co-simulation (README
"Deviations"), so the differences between the columns are the sampled-data effect; the limit is
the continuous-time loop the paper analyses. The metrics are the online ones (every macro step).

Outputs in DIR (default ``campaigns/convergence_<scenario stem>``): ``convergence.json`` (the
rows per h) and ``convergence.md`` (the table).

May import: errors, setup, execution, results, the standard library, numpy.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

CHANNELS = ("x", "y", "z", "theta", "psi")
LABELS = {"settling_time": "t_settle [s]", "max_abs_e_after": "max\\|e\\| after",
          "max_abs_U": "max\\|U\\|", "residual_band_after": "residual band", "iae": "IAE"}


def run_at(scenario: Path, h: float, out: Path, overrides=()) -> dict:
    """{(vehicle, channel): metrics row} of one run of ``scenario`` with step ``h``."""
    from ..execution.run import run_system, setup
    from ..results import metrics as M
    from ..setup.scenario import load_scenario

    sc = load_scenario(scenario, list(overrides) + [f"simulation.step={h!r}"])
    system = setup(sc, log=lambda msg="": None)
    run_dir = out / f"h{h:g}"
    res = run_system(system, out_dir=run_dir, overwrite=True, quiet=True, log=lambda m="": None,
                     postprocess="metrics")
    if not res.ok:
        raise RuntimeError(f"h = {h:g}: {res.message}")
    doc = json.loads((run_dir / M.METRICS_JSON).read_text(encoding="utf-8"))
    return {(r["vehicle"], r["channel"]): r for r in doc["rows"]}


def limit(hs, vs):
    """v0 of the polynomial in h (degree len − 1, at most 2) through the finest points; None if a
    value is missing or not finite."""
    import numpy as np

    pts = sorted(zip(hs, vs))[:3]
    if any(v is None or not math.isfinite(float(v)) for _, v in pts) or len(pts) < 2:
        return None
    h = np.array([p[0] for p in pts])
    v = np.array([float(p[1]) for p in pts])
    coef = np.polyfit(h, v, len(pts) - 1)
    return float(coef[-1])


def _f(x):
    if x is None:
        return "-"
    x = float(x)
    return "never" if math.isinf(x) else f"{x:.4g}"


def _lim_text(steps, vals) -> str:
    """The limit as text; "≈0" for a positive metric whose limit is below 5 % of its finest
    value (it vanishes with h, e.g. a band ∝ h: the fit's sign there is noise)."""
    v0 = limit(steps, vals)
    if v0 is None:
        return "-"
    pos = [float(x) for x in vals if x is not None and math.isfinite(float(x))]
    if pos and min(pos) > 0 and v0 < 0.05 * pos[-1]:
        return "≈0"
    return _f(v0)


def table(steps, runs: dict, metrics) -> str:
    """The markdown table: a row per vehicle and metric, a column per h and the limit."""
    vehicles = list(dict.fromkeys(v for v, _ in runs[steps[0]]))
    head = "| vehicle | metric | " + " | ".join(f"h = {h:g}" for h in steps) + " | h → 0 |"
    out = [head, "|---|---|" + "---|" * (len(steps) + 1)]
    for v in vehicles:
        for m in metrics:
            cells = []
            for h in steps:
                cells.append(" ".join(_f(runs[h][(v, c)].get(m)) for c in CHANNELS))
            lim = [_lim_text(steps, [runs[h][(v, c)].get(m) for h in steps]) for c in CHANNELS]
            cells.append(" ".join(lim))
            out.append(f"| {v} | {LABELS.get(m, m)} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    from ..errors import EXIT_SETUP, ScenarioError

    p = argparse.ArgumentParser(prog="python -m pppauv_cosim.campaigns.convergence",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("scenario")
    p.add_argument("--steps", type=float, nargs="+", default=[0.01, 0.005, 0.002])
    p.add_argument("--metrics", nargs="+",
                   default=["settling_time", "max_abs_e_after", "max_abs_U"])
    p.add_argument("--out", default=None)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    a = p.parse_args(argv)
    scen = Path(a.scenario)
    out = Path(a.out or f"campaigns/convergence_{scen.stem}")
    steps = sorted(a.steps, reverse=True)
    runs = {}
    try:
        for h in steps:
            print(f"h = {h:g} ...", flush=True)
            runs[h] = run_at(scen, h, out, a.overrides)
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_SETUP
    text = table(steps, runs, a.metrics)
    out.mkdir(parents=True, exist_ok=True)
    (out / "convergence.md").write_text(text, encoding="utf-8")
    (out / "convergence.json").write_text(json.dumps(
        {"scenario": str(scen), "overrides": a.overrides, "steps": steps,
         "rows": {f"{h:g}": list(r.values()) for h, r in runs.items()}}, indent=1,
        default=str), encoding="utf-8")
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
