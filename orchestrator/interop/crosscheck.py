"""``pppauv-cosim crosscheck OUTDIR``: an FMI cross-check submission for each built-in FMU.

::

    pppauv-cosim crosscheck OUTDIR [NAME ...] [--stop T] [--step H] [--no-results]
                                   [--no-verify] [--overwrite]

Writes, following the FMI Cross-Check rules 4.1 (github.com/modelica/fmi-cross-check),

    OUTDIR/fmus/2.0/cs/linux64/pppauv-cosim/<version>/<Model>/
        <Model>.fmu        the FMU, byte for byte
        <Model>_in.csv     the input signals (FMUs with inputs), one row per step
        <Model>_ref.csv    the reference solution of the exporting tool (<= 10 outputs)
        <Model>_ref.opt    StartTime, StopTime, StepSize, RelTol, OutputIntervalLength
        README.md          what the model is, how the reference was made, what a host needs

and, unless ``--no-results``, the import result of an independent tool, fmpy.simulate_fmu
(inputs from ``_in.csv``, communication step = StepSize):

    OUTDIR/results/2.0/cs/linux64/FMPy/<fmpy version>/pppauv-cosim/<version>/<Model>/
        passed | failed, <Model>_out.csv, README.md

Verification (unless ``--no-verify``): fmpy's cross-check validation of the whole tree
(``fmpy.cross_check.validate_vendor_repo.validate_repo``: file sizes, the modelDescription
against the schema, the CSV and opt rules, every result against its reference with
``fmpy.cross_check.validate_result``), plus the largest deviation of the fmpy result from the
reference. Exit status 0 when every check passes, 1 otherwise.

The reference run: instantiate, setupExperiment(StartTime, StopTime), enterInitializationMode,
the inputs at StartTime, exitInitializationMode, then per step t_k = StartTime + k*StepSize:
set the inputs of row k of ``_in.csv``, doStep(t_k, StepSize); the outputs are recorded every
OutputIntervalLength. That is our orchestrator's calling sequence for one FMU.
"""
from __future__ import annotations

import argparse
import math
import shutil
import sys
import warnings
from pathlib import Path

from ..errors import EXIT_FAILED, EXIT_OK, EXIT_SETUP, ScenarioError

TOOL = "pppauv-cosim"
PLATFORM = "linux64"
DEFAULT_NAMES = ("AuvPlant", "PPController", "FormationReference", "OceanDisturbance",
                 "NativeAuvPlant")
CH = ("x", "y", "z", "theta", "psi")
#: the (at most 10) outputs of each reference solution
REF_OUTPUTS = {
    "AuvPlant": ["x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r"],
    "NativeAuvPlant": ["x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r"],
    "PPController": ["tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N",
                     "Ud_hat_x", "Ud_hat_y", "Ud_hat_z", "Ud_hat_theta", "Ud_hat_psi"],
    # (theta_d, z_d_dot, psi_d_dot are constant and theta_d_dot is 0 up to round-off: a band of
    # 10 % of a round-off range would fail any importer)
    "FormationReference": ["x_d", "y_d", "z_d", "psi_d", "x_d_dot", "y_d_dot",
                           "x_d_ddot", "y_d_ddot"],
    "OceanDisturbance": ["dist_x", "dist_y", "dist_z", "dist_theta", "dist_psi"],
}
DESCRIPTION = {
    "AuvPlant": "5-DOF nonlinear REMUS 100 AUV (Prestero 2001) with ocean current, RK4 inside "
                "doStep (pythonfmu; FMU-CONTRACT section 1)",
    "NativeAuvPlant": "the same REMUS 100 plant as a native C FMU (no Python needed)",
    "PPController": "prescribed-performance integral fast terminal sliding-mode controller with "
                    "an implicit finite-time disturbance observer (pythonfmu; FMU-CONTRACT 2)",
    "FormationReference": "the helix reference of the formation leader (R = 60 m, 1000 s "
                          "period, 0.03 m/s climb) (pythonfmu; FMU-CONTRACT 3)",
    "OceanDisturbance": "the paper's section 6.3 lumped disturbances U_d(t) (pythonfmu; "
                        "FMU-CONTRACT 4)",
}


# ------------------------------------------------------------------------------ inputs

def _plant_inputs(t):
    """tau (saturating nothing), disturbance and a current ramping up over the first 2 s."""
    ramp = min(1.0, t / 2.0)
    return {"tau_X": 3.0 + 1.5 * math.sin(0.2 * t), "tau_Y": 2.0 * math.sin(0.13 * t + 0.3),
            "tau_Z": -1.0 + 2.0 * math.sin(0.07 * t), "tau_M": 0.3 * math.sin(0.31 * t),
            "tau_N": 0.8 * math.cos(0.17 * t), "dist_x": 0.02 * math.sin(0.5 * t),
            "dist_y": 0.01 * math.cos(0.3 * t), "dist_z": 0.015 * math.sin(0.2 * t + 1.0),
            "dist_theta": 0.002 * math.sin(0.4 * t), "dist_psi": 0.003 * math.cos(0.25 * t),
            "current_speed": 0.3 * ramp, "current_direction": 0.5235987755982988}


def _controller_inputs(t):
    """The leader's helix as the reference, a measured state starting off it and converging."""
    w, R, c = 2 * math.pi / 1000.0, 60.0, 0.03
    a = w * t
    ref = {"x_d": R * math.cos(a), "y_d": R * math.sin(a), "z_d": c * t, "theta_d": 0.0,
           "psi_d": a + math.pi / 2,
           "x_d_dot": -R * w * math.sin(a), "y_d_dot": R * w * math.cos(a), "z_d_dot": c,
           "theta_d_dot": 0.0, "psi_d_dot": w,
           "x_d_ddot": -R * w * w * math.cos(a), "y_d_ddot": -R * w * w * math.sin(a),
           "z_d_ddot": 0.0, "theta_d_ddot": 0.0, "psi_d_ddot": 0.0}
    d = math.exp(-t / 3.0)
    st = {"x": ref["x_d"] + 2.0 * d, "y": ref["y_d"] - 1.5 * d, "z": ref["z_d"] + 0.5 * d,
          "theta": 0.05 * d, "psi": ref["psi_d"] + 0.2 * d,
          "u": R * w * (1.0 - 0.3 * d), "v": 0.05 * d, "w": -0.02 * d, "q": -0.01 * d,
          "r": w * (1.0 + 0.5 * d)}
    return {**ref, **st}


INPUTS = {"AuvPlant": _plant_inputs, "NativeAuvPlant": _plant_inputs,
          "PPController": _controller_inputs}


# ------------------------------------------------------------------------------ CSV / opt

def _fmt(x: float) -> str:
    return repr(float(x))


def write_csv(path: Path, names: list, rows: list) -> None:
    with open(path, "w", newline="\n") as fh:
        fh.write(",".join(f'"{n}"' for n in ["time"] + list(names)) + "\n")
        for r in rows:
            fh.write(",".join(_fmt(x) for x in r) + "\n")


def write_opt(path: Path, start, stop, step, interval, rel_tol=1e-4) -> None:
    path.write_text(f"StartTime, {start!r}\nStopTime, {stop!r}\nStepSize, {step!r}\n"
                    f"RelTol, {rel_tol!r}\nOutputIntervalLength, {interval!r}\n")


# ------------------------------------------------------------------------------ reference

def reference_run(fmu: Path, inputs: dict | None, outputs: list, start: float, stop: float,
                  step: float, interval: float):
    """(rows of [t, outputs...]) of the fixed-step run described in the module docstring;
    ``inputs``: {'time': [...], name: [...]} on the step grid or None."""
    import shutil as _sh

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    var = {v.name: v for v in md.modelVariables}
    d = extract(str(fmu))
    try:
        f = FMU2Slave(guid=md.guid, unzipDirectory=d,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="ref")
        f.instantiate()
        f.setupExperiment(startTime=start, stopTime=stop)
        in_names = [n for n in inputs if n != "time"] if inputs else []
        in_vrs = [var[n].valueReference for n in in_names]
        out_vrs = [var[n].valueReference for n in outputs]
        n_steps = int(round((stop - start) / step))
        every = max(1, int(round(interval / step)))
        f.enterInitializationMode()
        if in_vrs:
            f.setReal(in_vrs, [inputs[n][0] for n in in_names])
        f.exitInitializationMode()
        rows = [[start] + f.getReal(out_vrs)]
        for k in range(n_steps):
            t = start + k * step
            if in_vrs:
                f.setReal(in_vrs, [inputs[n][k] for n in in_names])
            f.doStep(t, step)
            if (k + 1) % every == 0 or k + 1 == n_steps:
                rows.append([start + (k + 1) * step] + f.getReal(out_vrs))
        f.terminate()
        f.freeInstance()
    finally:
        _sh.rmtree(d, ignore_errors=True)
    return rows


def _readme(model, generation_tool, version, start, stop, step, interval, has_inputs, outputs):
    native = model == "NativeAuvPlant"
    host = ("a native C FMU: any FMI 2.0 co-simulation host on linux64, no Python needed."
            if native else
            "a pythonfmu FMU (needsExecutionTool): the host's Python interpreter runs the "
            "model and needs numpy; a C/C++ host (e.g. ecos' proxyfmu, an FMU checker) needs "
            "libpython3 preloaded (LD_PRELOAD) and a site-packages with numpy on PYTHONPATH.")
    seq = ["instantiate", f"setupExperiment({start}, stop {stop})", "enterInitializationMode"]
    if has_inputs:
        seq.append(f"the inputs of the first row of `{model}_in.csv`")
    seq.append("exitInitializationMode")
    per_step = (f"set the inputs of row k of `{model}_in.csv` (one row per step), "
                if has_inputs else "")
    return "\n".join([
        f"# {model} ({TOOL} {version})", "",
        f"{DESCRIPTION.get(model, model)}.", "",
        f"* FMI 2.0 co-simulation, platform {PLATFORM}, generation tool: {generation_tool}.",
        f"* Host requirements: {host}",
        f"* Reference solution `{model}_ref.csv` ({', '.join(outputs)}): computed by {TOOL} "
        f"{version} with a fixed communication step of {step} s from {start} s to {stop} s, "
        f"recorded every {interval} s: {', '.join(seq)}; then per step t_k = {start} + "
        f"k*{step}: {per_step}doStep(t_k, {step}).",
        f"* Reproduce: `pppauv-cosim crosscheck OUTDIR {model}`; the options are in "
        f"`{model}_ref.opt`.",
        "* Contact: the pppauv-cosim maintainers (see the project README).", ""])


# ------------------------------------------------------------------------------ the command

def write_submission(out: Path, names=DEFAULT_NAMES, stop=10.0, step=0.01, interval=0.1,
                     results=True, log=print) -> dict:
    """Write the submission (and the fmpy import results); returns per model the paths and,
    for results, the fmpy deviation. Builds the FMUs when missing or stale."""
    import fmpy
    import numpy as np
    from fmpy import read_model_description, simulate_fmu
    from fmpy.cross_check import validate_result
    from fmpy.util import read_csv

    from .. import __version__
    from ..fmus.build import ensure_built

    paths = ensure_built(names=list(names), log=None)
    summary = {}
    start = 0.0
    for model in names:
        fmu = paths[model]
        md = read_model_description(str(fmu))
        d = out / "fmus" / "2.0" / "cs" / PLATFORM / TOOL / __version__ / model
        d.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(fmu, d / f"{model}.fmu")
        outputs = REF_OUTPUTS.get(model) or [v.name for v in md.modelVariables
                                             if v.causality == "output" and v.type == "Real"][:10]
        real_inputs = [v.name for v in md.modelVariables
                       if v.causality == "input" and v.type == "Real"]
        inputs = None
        n = int(round((stop - start) / step))
        if real_inputs:
            gen = INPUTS.get(model)
            if gen is None:
                raise ScenarioError(f"{model} has inputs but no input signals are defined",
                                    file="crosscheck", hint="add it to crosscheck.INPUTS")
            ts = [start + k * step for k in range(n + 1)]
            vals = [gen(t) for t in ts]
            inputs = {"time": ts, **{nm: [v[nm] for v in vals] for nm in real_inputs}}
            write_csv(d / f"{model}_in.csv", real_inputs,
                      [[t] + [v[nm] for nm in real_inputs] for t, v in zip(ts, vals)])
        rows = reference_run(fmu, inputs, outputs, start, stop, step, interval)
        write_csv(d / f"{model}_ref.csv", outputs, [r for r in rows])
        write_opt(d / f"{model}_ref.opt", start, stop, step, interval)
        (d / "README.md").write_text(_readme(model, md.generationTool, __version__, start, stop,
                                             step, interval, inputs is not None, outputs))
        entry = {"dir": d}
        if results:
            kw = {}
            if inputs is not None:
                kw["input"] = read_csv(d / f"{model}_in.csv")
            res = simulate_fmu(str(d / f"{model}.fmu"), start_time=start, stop_time=stop,
                               output_interval=step, output=outputs, **kw)
            ref = read_csv(d / f"{model}_ref.csv")
            with warnings.catch_warnings():   # fmpy imports scipy.ndimage.filters
                warnings.simplefilter("ignore", DeprecationWarning)
                problem = validate_result(result=res, reference=ref, t_start=start, t_stop=stop)
            # deviation at the reference times
            idx = np.searchsorted(res["time"], ref["time"] - 1e-9)
            dev = max(float(np.max(np.abs(res[o][idx] - ref[o]) /
                                   np.maximum(np.abs(ref[o]), 1.0))) for o in outputs)
            r = (out / "results" / "2.0" / "cs" / PLATFORM / "FMPy" / fmpy.__version__ / TOOL /
                 __version__ / model)
            r.mkdir(parents=True, exist_ok=True)
            for f in ("passed", "failed"):
                (r / f).unlink(missing_ok=True)
            (r / ("passed" if problem is None else "failed")).write_text("")
            write_csv(r / f"{model}_out.csv", outputs,
                      [[row[0]] + [row[o] for o in outputs] for row in res])
            (r / "README.md").write_text(
                f"# {model}: imported by FMPy {fmpy.__version__}\n\n"
                f"`fmpy.simulate_fmu` with the inputs of `{model}_in.csv` (if any), communication "
                f"step {step} s (output_interval), {start} .. {stop} s; checked with "
                "`fmpy.cross_check.validate_result` against the exporter's reference"
                f"{'' if problem is None else ': ' + problem}. Largest deviation at the "
                f"reference times: {dev:.3g} (relative to max(|ref|, 1)).\n")
            entry.update(result_dir=r, problem=problem, deviation=dev)
        summary[model] = entry
        if log:
            extra = "" if not results else (f"; FMPy import {'passed' if entry['problem'] is None else 'FAILED: ' + entry['problem']}"
                                            f", max deviation {entry['deviation']:.3g}")
            log(f"{model}: {d}{extra}")
    return summary


def verify(out: Path):
    """fmpy's cross-check validation of the tree: (number of FMUs, of results, problems)."""
    from fmpy.cross_check.validate_vendor_repo import validate_repo

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)   # scipy.ndimage.filters in fmpy
        return validate_repo(str(out))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="pppauv-cosim crosscheck",
        description="Write an FMI cross-check submission (fmus/2.0/cs/linux64/pppauv-cosim/...) "
                    "for each built-in FMU and check it with fmpy's cross-check validation.")
    ap.add_argument("outdir", help="root of the submission (a vendor folder of fmi-cross-check)")
    ap.add_argument("names", nargs="*", help=f"FMUs (default: {' '.join(DEFAULT_NAMES)})")
    ap.add_argument("--stop", type=float, default=10.0, help="StopTime [s] (default 10)")
    ap.add_argument("--step", type=float, default=0.01, help="StepSize [s] (default 0.01)")
    ap.add_argument("--interval", type=float, default=0.1,
                    help="OutputIntervalLength of the reference [s] (default 0.1)")
    ap.add_argument("--no-results", action="store_true",
                    help="do not write the FMPy import results (results/...)")
    ap.add_argument("--no-verify", action="store_true", help="skip fmpy's validation")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace an existing pppauv-cosim submission in OUTDIR")
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:
        return EXIT_OK if exc.code in (0, None) else EXIT_SETUP
    from .. import __version__

    out = Path(args.outdir)
    names = args.names or list(DEFAULT_NAMES)
    unknown = [n for n in names if n not in DEFAULT_NAMES]
    if unknown:
        raise ScenarioError(f"unknown FMU(s) {', '.join(unknown)}", file="crosscheck",
                            hint="choose from " + ", ".join(DEFAULT_NAMES))
    if not (args.step > 0 and args.stop > args.step and args.interval >= args.step):
        raise ScenarioError("need 0 < step < stop and interval >= step", file="crosscheck",
                            hint="e.g. --stop 10 --step 0.01 --interval 0.1")
    mine = out / "fmus" / "2.0" / "cs" / PLATFORM / TOOL / __version__
    if mine.exists() and any(mine.iterdir()) and not args.overwrite:
        raise ScenarioError(f"'{mine}' exists", file=str(out),
                            hint="pass --overwrite to replace it")
    if mine.exists() and args.overwrite:
        shutil.rmtree(mine)
    summary = write_submission(out, names, stop=args.stop, step=args.step,
                               interval=args.interval, results=not args.no_results)
    failed = [m for m, e in summary.items() if e.get("problem")]
    if args.no_verify:
        return EXIT_FAILED if failed else EXIT_OK
    n_fmus, n_results, problems = verify(out)
    print(f"fmpy cross-check validation: {n_fmus} FMUs, {n_results} results, "
          f"{len(problems)} problems")
    for p in problems:
        print(f"  {p}")
    return EXIT_FAILED if problems or failed else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
