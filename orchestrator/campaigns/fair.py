"""The comparison laws at PP-IFTSMC's control effort (scenarios/fair_comparison.toml).

    python -m pppauv_cosim.campaigns.fair scenarios/fair_comparison.toml [--out DIR]
        [--criterion peak|energy|both] [--skip 1.0] [--tol 0.005] [--set KEY=VALUE ...]

The base scenario holds one AUV per law (a ``*_ctrl`` instance with ``parameters.law``), as the
§6.2 comparison. For every comparison law L and channel c the study finds the gain scale s_{L,c}
that makes L's effort in c equal PP-IFTSMC's, by bisection on log s:

* ``peak``: max|U_c| over t ≥ ``skip`` (the metrics window [skip, stop]: the first second, where
  every law answers the initial error with its largest U, is left out; ``--until`` ends the
  window before the run's end, e.g. at the end of the transient);
* ``energy``: ∫U_c² dt over the same window (the online metrics' ``int_U2``).

The scale multiplies the law's reaching gains: AFTSMC k1 and k2, FTSMC φ and γ_F, NTSMC φ
(:data:`GAINS`). The gains are one value per controller (all channels): one run evaluates every
law at the scale of one channel and gives that channel's result; the channels are decoupled in
η̈ coordinates (the exact inverse knows the current, SPEC §1), so s_{L,c} acts on c alone up to
the τ-hold coupling. Each bisection round is therefore one run per channel. The answer is the
largest scale whose effort is at most PP-IFTSMC's × (1 + ``tol``) (:func:`bisect`): the
bracket starts at s = 1 and widens by ×4 until the effort crosses that, then halves (in log s)
until it is 1 % wide.

Outputs in the study folder (default ``campaigns/fair_comparison``): ``fair.json`` (every run's
scales and rows), ``fair.md`` (per criterion a table: per law and channel the scale, the matched
effort against PP-IFTSMC's, settling time, max|e| after t_after and the residual band over the
"after" window) and ``fair.png`` (those three per channel, one row per criterion).

May import: errors, setup, execution, results, the standard library, numpy, matplotlib.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from pathlib import Path

CHANNELS = ("x", "y", "z", "theta", "psi")
REF_LAW = "pp_iftsmc"
#: the gains a law's scale multiplies (their defaults: SPEC §6.2)
GAINS = {"aftsmc": {"aftsmc_k1": 0.3, "aftsmc_k2": 0.3},
         "ftsmc": {"ftsmc_phi": 2.0, "ftsmc_gamma": 0.01},
         "ntsmc": {"ntsmc_phi": 10.0}}
#: an effort within this (relative) of PP-IFTSMC's counts as matched in the tables
MATCH = 0.02
#: the gain scales the bisection tries (outside: the effort is reported unmatched)
SCALE_RANGE = (1.0 / 256.0, 256.0)
CRITERIA = {"peak": ("max_abs_U", "max|U| over t >= skip"),
            "energy": ("int_U2", "integral of U^2 over t >= skip")}
METRICS = (("settling_time", "t_settle [s]"), ("max_abs_e_after", "max\\|e\\| after"),
           ("residual_band_after", "residual band"))


def controllers(data: dict) -> dict:
    """law -> (controller instance, vehicle name) of the base scenario (a controller instance
    ``<vehicle>_ctrl`` whose parameters set ``law``)."""
    out = {}
    for name, inst in (data.get("instances") or {}).items():
        law = (inst.get("parameters") or {}).get("law")
        if law and name.endswith("_ctrl"):
            out[law] = (name, name[:-len("_ctrl")])
    return out


class RunFailed(RuntimeError):
    """A run of the study failed; ``law``: the law whose vehicle the message names (or None)."""

    def __init__(self, law, message):
        super().__init__(message)
        self.law = law


class Study:
    """The runs of one study: ``run(scales)`` for {law: scale} returns the metrics rows of
    the run keyed (vehicle, channel) and the window rows keyed the same."""

    def __init__(self, scenario: Path, out: Path, overrides=(), skip: float = 1.0,
                 until: float | None = None):
        self.scenario = Path(scenario)
        self.data = tomllib.loads(self.scenario.read_text(encoding="utf-8"))
        self.ctrl = controllers(self.data)
        missing = [law for law in (REF_LAW, *GAINS) if law not in self.ctrl]
        if missing:
            from ..errors import ScenarioError

            raise ScenarioError(f"no controller instance with law = {', '.join(missing)}; add "
                                "one '<vehicle>_ctrl' instance per law", file=str(scenario),
                                key="instances")
        self.base = {law: {k: float(((self.data["instances"][c].get("parameters") or {})
                                     .get(k, v))) for k, v in GAINS[law].items()}
                     for law, (c, _) in self.ctrl.items() if law in GAINS}
        self.out = Path(out)
        self.overrides = list(overrides)
        self.skip = float(skip)
        self.until = until
        self.runs = []

    def overrides_for(self, scales: dict) -> list:
        sets = []
        for law, s in scales.items():
            ctrl = self.ctrl[law][0]
            for k, v in self.base[law].items():
                sets.append(f"instances.{ctrl}.parameters.{k}={v * s!r}")
        return sets

    def run(self, scales: dict):
        from ..execution.run import run_system, setup
        from ..results import metrics as M
        from ..setup.scenario import load_scenario

        sets = self.overrides + self.overrides_for(scales)
        sim = load_scenario(self.data, sets).simulation
        stop = sim.start + sim.n_steps * sim.step
        end = min(stop, float(self.until)) if self.until is not None else stop
        sc = load_scenario(self.data, sets + [f"metrics.windows=[[{self.skip!r}, {end!r}]]"])
        system = setup(sc, log=lambda msg="": None)
        run_dir = self.out / "runs" / f"{len(self.runs):04d}"
        res = run_system(system, out_dir=run_dir, overwrite=True, quiet=True,
                         log=lambda m="": None, postprocess="metrics")
        if not res.ok:
            self.runs.append({"scales": scales, "folder": str(run_dir), "failed": res.message})
            vehicle = str(res.message).split(" ")[0]     # "<plant instance> (<model>): ..."
            law = next((k for k, (_, v) in self.ctrl.items() if v == vehicle), None)
            raise RunFailed(law, res.message)
        doc = json.loads((run_dir / M.METRICS_JSON).read_text(encoding="utf-8"))
        rows = {(r["vehicle"], r["channel"]): r for r in doc["rows"]}
        win = {(r["vehicle"], r["channel"]): r for r in doc["windows"] or []}
        self.runs.append({"scales": scales, "folder": str(run_dir), "stop": stop})
        return rows, win


def bisect(study: Study, key: str, tol: float = 0.005, max_iter: int = 18, log=print,
           bracket: float = 0.01) -> dict:
    """{"target", "pp", "best", "at1"}: per comparison law and channel the **largest** gain scale
    whose effort ``key`` (a window column) is at most PP-IFTSMC's × (1 + ``tol``) -- the
    strongest version of the law at PP-IFTSMC's effort (module doc). Where the effort is flat in
    the scale (after the transient U ≈ −U_d for every law, so max|U| is sup|U_d|), every scale
    below the answer has the same effort; the answer is where it starts to rise. Bisection on
    log s until the bracket is narrower than ``bracket`` (relative) or ``max_iter`` rounds;
    ``best[(law, c)]``: scale, value, target, err (|value/target − 1|), the run's row and window
    row at that scale, ``matched`` (the effort within :data:`MATCH` of PP-IFTSMC's; False where
    no scale in :data:`SCALE_RANGE`, or none short of a failing one, reaches it)."""
    laws = list(GAINS)
    rows, win = study.run({law: 1.0 for law in laws})
    pp = study.ctrl[REF_LAW][1]
    target = {c: win[(pp, c)][key] for c in CHANNELS}
    state, best, at1 = {}, {}, {}

    def record(law, c, s, rows, win):
        v = study.ctrl[law][1]
        val = win[(v, c)][key]
        return {"scale": s, "value": val, "target": target[c],
                "err": abs(val / target[c] - 1.0), "row": rows[(v, c)], "window": win[(v, c)]}

    def note(law, c, s, rows, win):
        r = record(law, c, s, rows, win)
        st = state.setdefault((law, c), {"lo": None, "hi": None, "low": None})
        if r["value"] <= target[c] * (1.0 + tol):
            if st["lo"] is None or s > st["lo"]:
                st["lo"], best[(law, c)] = s, r
        else:
            st["hi"] = s if st["hi"] is None else min(st["hi"], s)
            if st["low"] is None or r["value"] < st["low"]["value"]:
                st["low"] = r                  # the closest from above (if nothing is within)
        return r

    for law in laws:
        for c in CHANNELS:
            r = note(law, c, 1.0, rows, win)
            at1[(law, c)] = r["value"] / r["target"]
    pp_rows = {c: rows[(pp, c)] for c in CHANNELS}

    def proposal(st):
        lo, hi = st["lo"], st["hi"]
        if lo is not None and hi is not None:
            return None if hi / lo < 1.0 + bracket else math.sqrt(lo * hi)
        s = lo * 4.0 if lo is not None else hi / 4.0
        return s if SCALE_RANGE[0] <= s <= SCALE_RANGE[1] else None

    for it in range(max_iter):
        todo = {c: {} for c in CHANNELS}
        for (law, c), st in state.items():
            s = proposal(st)
            if s is not None:
                todo[c][law] = s
        if not any(todo.values()):
            break
        for c, scales in todo.items():
            while scales:
                full = {law: scales.get(law, state[(law, c)]["lo"] or 1.0) for law in laws}
                try:
                    rows, win = study.run(full)
                except RunFailed as e:
                    if e.law not in scales:
                        raise
                    # a gain scale that makes the run fail is never the answer: it bounds the
                    # bracket from above
                    s = scales.pop(e.law)
                    st = state[(e.law, c)]
                    st["hi"] = s if st["hi"] is None else min(st["hi"], s)
                    log(f"  {e.law} {c}: scale {s:.4g} failed: {e}")
                    continue
                for law, s in scales.items():
                    note(law, c, s, rows, win)
                break
        open_ = sum(proposal(st) is not None for st in state.values())
        log(f"  {key}: round {it + 1}: {open_} of {len(state)} brackets still open")
    for (law, c), st in state.items():
        if (law, c) not in best:               # above PP-IFTSMC's effort at every scale tried
            best[(law, c)] = dict(st["low"])
        best[(law, c)]["matched"] = best[(law, c)]["err"] <= MATCH
    return {"target": target, "pp": pp_rows, "best": best, "at1": at1}


def _num(x):
    """A metrics.json value as a float (None stays None; "inf" -> inf)."""
    if x is None:
        return None
    try:
        return float(x)
    except (TypeError, ValueError):
        return None


def _fmt(x, digits=3):
    x = _num(x)
    if x is None:
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "never"
    return f"{x:.{digits}g}"


def markdown(results: dict, skip: float, until: float | None = None) -> str:
    """The tables of :func:`bisect`'s results per criterion (module doc)."""
    out = []
    for crit, res in results.items():
        key, text = CRITERIA[crit]
        text = text.replace("skip", f"{skip:g} s") + (f" and <= {until:g} s" if until else "")
        out.append(f"**Equal {text}** (per channel x y z theta psi)\n")
        out.append("| law | effort / PP-IFTSMC's at the given gains | gain scale | effort / "
                   "PP-IFTSMC's | " + " | ".join(t for _, t in METRICS) + " |")
        out.append("|---|---|---|---|" + "---|" * len(METRICS))
        pp = res["pp"]
        out.append(f"| PP-IFTSMC | {' '.join(_fmt(res['target'][c]) for c in CHANNELS)} (its "
                   "own) | 1 | 1 | " + " | ".join(" ".join(_fmt(pp[c][m]) for c in CHANNELS)
                                                  for m, _ in METRICS) + " |")
        for law in GAINS:
            b = [res["best"][(law, c)] for c in CHANNELS]
            out.append(f"| {law.upper()} | {' '.join(_fmt(res['at1'][(law, c)], 4) for c in CHANNELS)}"
                       f" | {' '.join(_fmt(x['scale']) for x in b)} | "
                       f"{' '.join(_fmt(x['value'] / x['target'], 4) + ('' if x['matched'] else '!') for x in b)} | "
                       + " | ".join(" ".join(_fmt(x['row'][m]) for x in b) for m, _ in METRICS)
                       + " |")
        out.append("")
    out.append("(!: not matched within 2 %: no gain scale in 1/256 to 256, or none short of a "
               "failing run, brings the effort to PP-IFTSMC's)\n")
    return "\n".join(out)


def figure(results: dict, path: Path) -> None:
    """fair.png: per criterion (rows) settling time, max|e| after, residual band (columns), per
    channel one bar per law."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    laws = [REF_LAW, *GAINS]
    fig, axes = plt.subplots(len(results), len(METRICS), figsize=(13, 3.6 * len(results)),
                             squeeze=False)
    x = np.arange(len(CHANNELS))
    w = 0.8 / len(laws)
    for i, (crit, res) in enumerate(results.items()):
        for j, (m, label) in enumerate(METRICS):
            ax = axes[i][j]
            for k, law in enumerate(laws):
                vals = [(res["pp"][c][m] if law == REF_LAW else res["best"][(law, c)]["row"][m])
                        for c in CHANNELS]
                vals = [np.nan if _num(v) is None or math.isinf(_num(v)) else _num(v)
                        for v in vals]
                ax.bar(x + (k - (len(laws) - 1) / 2) * w, vals, w, label=law.upper())
            ax.set_xticks(x, CHANNELS)
            if m != "settling_time":
                ax.set_yscale("log")
            ax.set_title(f"{label.replace(chr(92), '')} at equal {CRITERIA[crit][0]}")
            ax.grid(True, axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    from ..errors import EXIT_SETUP, ScenarioError

    p = argparse.ArgumentParser(prog="python -m pppauv_cosim.campaigns.fair",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("scenario")
    p.add_argument("--out", default="campaigns/fair_comparison")
    p.add_argument("--criterion", choices=("peak", "energy", "both"), default="both")
    p.add_argument("--skip", type=float, default=1.0, help="effort over t >= SKIP s (1)")
    p.add_argument("--until", type=float, default=None,
                   help="effort over t <= UNTIL s (default: the run's end)")
    p.add_argument("--tol", type=float, default=0.005,
                   help="effort at most PP-IFTSMC's x (1 + TOL) (0.005)")
    p.add_argument("--max-iter", type=int, default=18)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    a = p.parse_args(argv)
    try:
        study = Study(Path(a.scenario), Path(a.out), a.overrides, a.skip, a.until)
        results = {}
        for crit in (("peak", "energy") if a.criterion == "both" else (a.criterion,)):
            print(f"{crit}: bisection on the gain scale of {', '.join(GAINS)}")
            results[crit] = bisect(study, CRITERIA[crit][0], a.tol, a.max_iter)
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_SETUP
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {crit: {"target": r["target"],
                  "pp": {c: r["pp"][c] for c in CHANNELS},
                  "best": {f"{law}.{c}": v for (law, c), v in r["best"].items()},
                  "at1": {f"{law}.{c}": v for (law, c), v in r["at1"].items()}}
           for crit, r in results.items()}
    (out / "fair.json").write_text(json.dumps({"scenario": str(a.scenario), "skip": a.skip,
                                               "runs": study.runs, "results": doc},
                                              indent=1, default=str), encoding="utf-8")
    text = markdown(results, a.skip, a.until)
    (out / "fair.md").write_text(text, encoding="utf-8")
    figure(results, out / "fair.png")
    print(text)
    print(f"{len(study.runs)} runs; {out / 'fair.md'}, {out / 'fair.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
