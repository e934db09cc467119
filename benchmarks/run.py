"""Speed of the co-simulation against the math itself (issue 5). Not part of the test suite.

    python -m benchmarks.run              # everything (about 7 minutes on 2 shared cores)
    python -m benchmarks.run --quick      # shorter runs, 2 repeats (about 2 minutes)
    python -m benchmarks.run --sections tables,scaling --followers 4,64 --json out.json

For scenarios/formation.toml with N = 1, 4, 16, 64 followers (N + 1 vehicles) at the scenario's
step (h = 0.01 s, all outputs recorded every 0.1 s) it prints:

1. the co-simulation with the orchestrator's master (Gauss–Seidel): loop wall time, simulated
   seconds per wall second, µs per vehicle-step (wall and CPU); the same with the optional
   compiled master (orchestrator/fastloop.py); the same closed loop as direct calls of the
   fmu_src math without FMI (benchmarks/direct.py, the in-process floor); their ratios; the
   largest difference between co-simulation and direct loop (plant states and τ at every
   output sample; 0 = bit-identical); setup time; peak resident memory of the worker;
2. the same with the plant replaced by the native C FMU (scenarios/formation_native_plant.toml);
3. a profile: the cost stack (direct math -> the FMUs' Python slaves called directly
   (benchmarks/slaves.py) -> co-simulation; the master alone with C no-op FMI functions) and
   the per-call shares (getReal, setReal, doStep, recording, master bookkeeping; inside: the
   slaves' Python methods, pythonfmu's C glue);
4. scaling: µs per vehicle-step at N = 4 and N = 64 over the same simulated time;
5. the one-vehicle loop run by ecospy in-process on the same FMUs (Jacobi) against our master
   in Jacobi mode;
6. the recorder's memory against step count and output interval (tracemalloc);
7. the targets of issue 5, measured in this run;
8. issue 10: the pythonfmu and the all-native formation side by side with the CLI command
   (``--stop 200 --no-postprocess``, N = 2 and 16), the ratios, and the master's own overhead
   per vehicle-step of the compiled loop (benchmarks/native_speed.py).

Sections 1-7 run the Python master (``simulation.master = "python"``, the reference loop;
"compiled" there is fastloop.py); section 8 the default (``auto``: the C loop of
execution/cloop.c) against it.

Each configuration runs in its own worker process (clean peak memory, no FMU module state
shared between configurations). Times are the best of ``--repeat`` runs, co-simulation and
direct runs interleaved (and ecospy/ours, N = 4/N = 64 in alternating workers), so that load
from other processes hits both alike; the loop is timed without instantiation and
initialization (reported separately as setup). Targets are judged on process CPU time, which
is less disturbed by other processes on a shared machine than wall time (both are printed).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SCEN = {"python": ROOT / "scenarios" / "formation.toml",
        "native": ROOT / "scenarios" / "formation_native_plant.toml"}


# ---------------------------------------------------------------------------------------------
# workers (run in a child process, print one JSON line)

def _system(spec):
    from pppauv_cosim.execution.run import setup

    ov = [f"simulation.stop={spec['stop']}", f"formation.followers={spec['N']}",
          f'simulation.master="{spec.get("master", "python")}"']   # sections 1-7: the Python master
    if spec.get("algorithm"):
        ov.append(f'simulation.algorithm="{spec["algorithm"]}"')
    if spec.get("step"):
        ov.append(f"simulation.step={spec['step']}")
    if spec.get("output_interval"):
        ov.append(f"simulation.output_interval={spec['output_interval']}")
    if spec.get("signals"):
        ov.append("outputs.signals=[" + ", ".join(f"'{x}'" for x in spec["signals"]) + "]")
    return setup(SCEN[spec.get("plant", "python")], ov)


def _maxdiff(series, rec):
    import numpy as np

    worst, where = 0.0, None
    for k, vals in rec.items():
        if k == "time":
            continue
        a = np.asarray(vals, dtype=float)
        b = np.asarray(series[k], dtype=float)
        if a.shape != b.shape:
            return float("inf"), f"{k}: {a.shape} vs {b.shape} samples"
        d = float(np.max(np.abs(a - b))) if a.size else 0.0
        if d > worst or where is None:
            worst, where = d, k
    return worst, where


def worker_table(spec):
    """Co-simulation and direct loop of one configuration, interleaved ``repeat`` times."""
    import numpy as np

    from benchmarks.direct import DirectLoop
    from benchmarks.instrument import run_master

    t0 = time.perf_counter()
    system = _system(spec)
    t_system = time.perf_counter() - t0
    out = {"spec": spec, "vehicles": len(system.vehicles), "steps": system.simulation.n_steps,
           "sim_seconds": system.simulation.n_steps * system.simulation.step,
           "signals": len(system.signals), "instances": len(system.instances),
           "system_setup_s": t_system, "cosim": [], "direct": []}
    series = None
    out["compiled"] = []
    for r in range(spec["repeat"]):
        w0 = time.perf_counter()
        m, rec = run_master(system, record=spec.get("record", True))
        total = time.perf_counter() - w0
        out["cosim"].append({"wall": m.loop_wall, "cpu": m.loop_cpu,
                             "setup": total - m.loop_wall})
        if r == 0:
            series = rec.series() if rec is not None else None
            out["rows"] = rec.rows if rec is not None else 0
        if spec.get("compiled", True):
            mc, recc = run_master(system, record=spec.get("record", True), compiled=True)
            out["compiled"].append({"wall": mc.loop_wall, "cpu": mc.loop_cpu})
            if r == 0 and recc is not None:
                sc = recc.series()
                out["compiled_identical"] = all(
                    np.array_equal(sc[k], series[k]) for k in series)
        if spec.get("direct", True):
            d = DirectLoop(system)
            _, drec = d.run()
            out["direct"].append({"wall": d.wall, "cpu": d.cpu})
    if spec.get("direct", True) and series is not None:
        out["maxdiff"], out["maxdiff_at"] = _maxdiff(series, drec)
    out["maxrss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def worker_profile(spec):
    """Per-call shares (instrumented runs) and the cost stack: direct math, the slaves called
    in Python, the master with no-op FMI functions, the co-simulation (CPU time, best of
    ``repeat``, interleaved)."""
    from benchmarks import slaves
    from benchmarks.direct import DirectLoop
    from benchmarks.instrument import profile_master, run_master, run_noop_master

    system = _system(spec)
    prof = profile_master(system, repeat_plain=1)
    prof = {k: (list(v) if isinstance(v, tuple) else v) for k, v in prof.items()}
    stack = {k: [] for k in ("direct", "slaves", "noop", "noop_compiled", "cosim",
                             "compiled")}
    for _ in range(spec.get("repeat", 2)):
        d = DirectLoop(system)
        d.run()
        stack["direct"].append(d.cpu)
        if slaves.supported(system):
            sl = slaves.SlaveLoop(system)
            sl.run()
            stack["slaves"].append(sl.cpu)
        stack["noop"].append(run_noop_master(system).loop_cpu)
        stack["noop_compiled"].append(run_noop_master(system, compiled=True).loop_cpu)
        stack["cosim"].append(run_master(system)[0].loop_cpu)
        stack["compiled"].append(run_master(system, compiled=True)[0].loop_cpu)
    return {"spec": spec, "vehicles": len(system.vehicles), "steps": system.simulation.n_steps,
            "profile": prof, "stack": {k: (min(v) if v else None) for k, v in stack.items()}}


def worker_ecos(spec):  # noqa: D401 - see run_ecos
    from benchmarks.ecos import run_ecos

    if spec.get("pin") is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, set(spec["pin"]))
    system = _system(spec)
    best = None
    for _ in range(spec["repeat"]):
        wall, cpu, rec, info = run_ecos(system)
        if best is None or wall < best[0]:
            best = (wall, cpu, rec, info)
    wall, cpu, rec, info = best
    return {"spec": spec, "vehicles": len(system.vehicles), "steps": system.simulation.n_steps,
            "wall": wall, "cpu": cpu, "rec": rec, "info": info,
            "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def worker_jacobi(spec):
    """Our master in Jacobi mode and the Jacobi direct loop; returns the samples too (for the
    comparison with ecospy)."""
    from benchmarks.direct import DirectLoop
    from benchmarks.instrument import run_master

    system = _system(spec)
    co, cc, di = [], [], []
    for r in range(spec["repeat"]):
        m, rec = run_master(system, record=spec.get("record", True))
        co.append({"wall": m.loop_wall, "cpu": m.loop_cpu})
        if r == 0:
            series = rec.series()
        mc, _ = run_master(system, record=spec.get("record", True), compiled=True)
        cc.append({"wall": mc.loop_wall, "cpu": mc.loop_cpu})
        d = DirectLoop(system)
        _, drec = d.run()
        di.append({"wall": d.wall, "cpu": d.cpu})
    md, at = _maxdiff(series, drec)
    keys = [k for k in drec if k != "time"]
    return {"spec": spec, "vehicles": len(system.vehicles), "steps": system.simulation.n_steps,
            "cosim": co, "compiled": cc, "direct": di, "maxdiff": md, "maxdiff_at": at,
            "rec": {k: [float(x) for x in series[k]] for k in ["time"] + keys}}


def worker_memory(spec):
    """tracemalloc peak of a master run (instantiation to the end), and the recorder's
    in-memory table, for one (step, output interval, stop) variant."""
    import tracemalloc

    from benchmarks.instrument import TimedMaster, make_recorder

    system = _system(spec)
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    rec = make_recorder(system) if spec.get("record", True) else None
    m = TimedMaster(system, recorder=rec)
    m.run()
    if rec is not None:
        rec.close()
    cur, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    table = 0
    if rec is not None:
        table = rec._mem.nbytes      # the preallocated in-memory copy (rows x columns x 8 B)
    return {"spec": spec, "steps": system.simulation.n_steps,
            "rows": rec.rows if rec is not None else 0,
            "columns": len(system.signals) + 1, "peak_mb": (peak - base) / 2**20,
            "table_mb": table / 2**20}


WORKERS = {"table": worker_table, "profile": worker_profile, "ecos": worker_ecos,
           "jacobi": worker_jacobi, "memory": worker_memory}


def _spawn(spec, timeout=3600):
    cmd = [sys.executable, "-m", "benchmarks.run", "--worker", json.dumps(spec)]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=str(ROOT), env=env,
                       timeout=timeout)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if r.returncode != 0 or not lines:
        tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-15:])
        return {"spec": spec, "error": f"worker exit {r.returncode}: {tail}"}
    return json.loads(lines[-1])


# ---------------------------------------------------------------------------------------------
# report

def machine_info() -> dict:
    model = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    vers = {}
    from importlib import metadata

    for pkg in ("fmpy", "pythonfmu", "ecospy", "numpy"):
        try:
            vers[pkg] = metadata.version(pkg)
        except Exception:
            vers[pkg] = None
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    return {"nproc": os.cpu_count(), "cpu": model, "python": platform.python_version(),
            "platform": platform.platform(), "packages": vers, "loadavg": load}


def _best(runs, key="wall"):
    return min(r[key] for r in runs) if runs else float("nan")


def _us(sec, steps, veh):
    return sec / steps / veh * 1e6


def print_table(title, rows, out):
    out(f"\n{title}")
    hdr = (f"{'N':>3} {'veh':>4} {'sim s':>5} {'steps':>5} | {'loop s':>6} {'sim-s/s':>7} "
           f"{'us/veh-step':>11} {'(cpu)':>6} | {'compiled':>8} | {'direct':>6} {'(cpu)':>6} | "
           f"{'ratio':>5} {'(cpu)':>5} {'compiled':>8} | {'max|diff|':>9} | {'setup s':>7} "
           f"{'RSS MB':>6}")
    out(hdr)
    out("-" * len(hdr))
    for r in rows:
        if "error" in r:
            out(f"{r['spec']['N']:>3}  ERROR {r['error']}")
            continue
        n, v = r["steps"], r["vehicles"]
        cw, cc = _best(r["cosim"]), _best(r["cosim"], "cpu")
        dw, dc = _best(r["direct"]), _best(r["direct"], "cpu")
        kc = _best(r["compiled"], "cpu") if r.get("compiled") else float("nan")
        setup = min(x["setup"] for x in r["cosim"])
        note = "  (scaling reference)" if r["spec"].get("note") else ""
        same = "" if r.get("compiled_identical", True) else " COMPILED DIFFERS"
        out(f"{r['spec']['N']:>3} {v:>4} {r['sim_seconds']:>5.0f} {n:>5} | {cw:>6.2f} "
            f"{r['sim_seconds'] / cw:>7.2f} {_us(cw, n, v):>11.1f} {_us(cc, n, v):>6.1f} | "
            f"{_us(kc, n, v):>8.1f} | {_us(dw, n, v):>6.1f} {_us(dc, n, v):>6.1f} | "
            f"{cw / dw:>5.2f} {cc / dc:>5.2f} {kc / dc:>8.2f} | {r['maxdiff']:>9.2g} | "
            f"{setup:>7.2f} {r['maxrss_mb']:>6.0f}{note}{same}")
    out("  loop s: wall time of the fixed-step loop (setup = instantiate + initialize, not in it); "
        "us/veh-step = loop time / (steps x vehicles), wall and (cpu) = process CPU time;")
    out("  compiled: the same run with orchestrator/fastloop.py's compiled algorithm (optional, "
        "not the default; cpu); direct: the closed loop as direct calls of the fmu_src math;")
    out("  ratio = co-simulation / direct (wall, cpu, compiled cpu); max|diff|: largest "
        "|co-simulation - direct| over the plant states and tau of all vehicles at every "
        "output sample; RSS: peak resident memory of the worker process.")


def print_profile(res, out):
    if "error" in res:
        out(f"  profile ERROR {res['error']}")
        return
    p, n, v = res["profile"], res["steps"], res["vehicles"]
    spec = res["spec"]
    inst = p["instrumented"]

    def us(k):
        return _us(p[k][0], n, v)

    out(f"\n  N = {spec['N']} ({v} vehicles, {spec.get('plant', 'python')} plant, {n} steps)")
    st = res.get("stack") or {}
    if st.get("cosim"):
        def u(k):
            return _us(st[k], n, v) if st.get(k) else float("nan")

        out("  cost stack (us per vehicle-step, CPU time, best of the runs):")
        out(f"    direct math (the floor)                               {u('direct'):>7.1f}")
        if st.get("slaves"):
            out(f"    the FMUs' Python slaves called directly (no FMI)       {u('slaves'):>7.1f}"
                f"   slave layer +{u('slaves') - u('direct'):.1f}")
        out(f"    co-simulation, orchestrator master                     {u('cosim'):>7.1f}"
            + (f"   pythonfmu C glue + ctypes + master +{u('cosim') - u('slaves'):.1f}"
               if st.get("slaves") else ""))
        out(f"    co-simulation, compiled master (fastloop)              {u('compiled'):>7.1f}")
        out(f"    the master alone (every FMI call a C no-op)            {u('noop'):>7.1f}"
            f"   compiled: {u('noop_compiled'):.1f}")
    out(f"  per-call shares (one instrumented run, {_us(inst, n, v):.1f} us/veh-step wall):")
    out(f"    {'item':<36} {'us/veh-step':>11} {'share':>6} {'calls/veh-step':>14}")
    timed = 0.0
    for label, k in (("fmi2GetReal (loop)", "getReal"), ("fmi2SetReal (loop)", "setReal"),
                     ("fmi2DoStep", "doStep"), ("recording (Master._sample)", "recording")):
        timed += us(k)
        calls = p[k][1] / n / v
        out(f"    {label:<36} {us(k):>11.2f} {us(k) / _us(inst, n, v):>6.1%} {calls:>14.2f}")
    rest = _us(inst, n, v) - timed
    out(f"    {'master bookkeeping (the rest)':<36} {rest:>11.2f} {rest / _us(inst, n, v):>6.1%}")
    out("    inside, from a run with the slaves' Python methods timed:")
    for label, k in (("PppauvSlave.get_real", "py_get_real"),
                     ("PppauvSlave.set_real", "py_set_real"),
                     ("PppauvSlave.do_step (wrapper + model)", "py_do_step"),
                     ("  the models' _step (math + glue)", "py_model_step")):
        out(f"    {label:<40} {us(k):>7.2f} us/veh-step")
    glue = (us("getReal") - us("py_get_real")) + (us("setReal") - us("py_set_real")) + \
        (us("doStep") - us("py_do_step"))
    out(f"    pythonfmu C glue + ctypes (FMI calls minus their Python methods): {glue:.1f} "
        "us/veh-step")


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.run", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="short runs, 2 repeats")
    ap.add_argument("--repeat", type=int, default=None, help="runs per configuration (best of)")
    ap.add_argument("--followers", default="1,4,16,64", help="comma-separated N")
    ap.add_argument("--no-native", action="store_true", help="skip the NativeAuvPlant table")
    ap.add_argument("--no-ecos", action="store_true", help="skip the ecospy comparison")
    ap.add_argument("--sections", default="tables,profile,ecos,scaling,memory,native",
                    help="comma-separated subset of tables,profile,ecos,scaling,memory,native")
    ap.add_argument("--json", metavar="FILE", help="also write every measurement as JSON")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        spec = json.loads(args.worker)
        res = WORKERS[spec["kind"]](spec)
        print(json.dumps(res))
        return 0

    from pppauv_cosim.fmus.build import ensure_built

    ensure_built(["AuvPlant", "PPController", "FormationReference", "OceanDisturbance",
                  "NativeAuvPlant"], log=None)
    lines = []

    def out(s=""):
        print(s, flush=True)
        lines.append(s)

    quick = args.quick
    repeat = args.repeat or (2 if quick else 3)
    stops = {1: 10 if quick else 30, 4: 10 if quick else 30, 16: 5 if quick else 20,
             64: 2 if quick else 5}
    Ns = [int(x) for x in args.followers.split(",") if x.strip()]
    info = machine_info()
    wall0 = time.perf_counter()
    out("pppauv-cosim benchmark (issue 5): scenarios/formation.toml, h = 0.01 s, all outputs "
        "recorded every 0.1 s")
    out(f"machine: nproc {info['nproc']}, {info['cpu']}, Python {info['python']}, "
        f"{info['platform']}")
    out("packages: " + ", ".join(f"{k} {v}" for k, v in info["packages"].items()))
    if info["loadavg"]:
        out(f"load average at start: {info['loadavg'][0]:.2f} (other processes share the CPUs: "
            f"times are best of {repeat})")
    out("command: python -m benchmarks.run" + (" --quick" if quick else ""))
    stop_txt = ", ".join(f"N = {n}: {stops.get(n, 5)} s" for n in Ns)
    out(f"simulated time per run: {stop_txt} (N = followers; N + 1 vehicles)")

    sections = set(x.strip() for x in args.sections.split(","))
    plants = ["python"] if args.no_native else ["python", "native"]
    results = {"machine": info, "tables": {}, "profiles": [], "ecos": None, "memory": [],
               "scaling": {}}
    for plant in plants if "tables" in sections else []:
        rows = []
        for N in Ns:
            rows.append(_spawn({"kind": "table", "N": N, "stop": stops.get(N, 5), "plant": plant,
                                "repeat": repeat}))
        results["tables"][plant] = rows
        title = ("1. co-simulation (orchestrator master, Gauss-Seidel, pythonfmu AuvPlant) vs "
                 "direct math" if plant == "python" else
                 "2. the same with the native C plant (NativeAuvPlant.fmu; the direct loop "
                 "stays Python math)")
        print_table(title, rows, out)

    if "profile" in sections:
        out("\n3. profile: where a vehicle-step goes")
    for plant in plants if "profile" in sections else []:
        for N in [n for n in (4, 64) if n in Ns]:
            res = _spawn({"kind": "profile", "N": N, "stop": stops[N], "plant": plant,
                          "repeat": 2})
            results["profiles"].append(res)
            print_profile(res, out)

    if "scaling" in sections:
        scaling(results, plants, stops, repeat, out)

    if not args.no_ecos and "ecos" in sections:
        out("\n5. one vehicle (the leader), Jacobi: ecospy 0.7.2 in-process vs our master, "
            "the same FMU files")
        stop = 10 if quick else 30
        # alternate the two workers so that load from other processes hits both alike
        # both record the same 15 signals (plant state and tau) every 0.1 s
        from benchmarks.direct import ETA, NU, TAU

        sig = [f"leader.{n}" for n in ETA + NU] + [f"leader_ctrl.{n}" for n in TAU]
        ecos_runs, jac_runs = [], []
        for _ in range(max(repeat, 5)):    # ecospy's step time varies a lot between runs
            ecos_runs.append(_spawn({"kind": "ecos", "N": 0, "stop": stop,
                                     "algorithm": "jacobi", "repeat": 1, "signals": sig}))
            jac_runs.append(_spawn({"kind": "jacobi", "N": 0, "stop": stop,
                                    "algorithm": "jacobi", "repeat": 1, "signals": sig}))
        good_e = [r for r in ecos_runs if "error" not in r]
        good_j = [r for r in jac_runs if "error" not in r]
        eco = dict(min(good_e, key=lambda r: r["wall"])) if good_e else ecos_runs[0]
        if good_e:
            eco["cpu"] = min(r["cpu"] for r in good_e)
        jac = dict(good_j[0]) if good_j else jac_runs[0]
        for k in ("cosim", "compiled", "direct"):
            if good_j:
                jac[k] = [x for r in good_j for x in r[k]]
        if "error" in eco or "error" in jac:
            lines = [ln.strip() for ln in str(eco.get("error") or jac.get("error")).splitlines()]
            why = ([ln for ln in lines if ln] or ["unknown error"])[-1][:300]
            out(f"  skipped: {why}")
            results["ecos"] = {"skipped": why}
        else:
            results["ecos"] = {"ecos": {k: v for k, v in eco.items() if k != "rec"},
                               "ours": {k: v for k, v in jac.items() if k != "rec"}}
            import numpy as np

            n = jac["steps"]
            worst = 0.0
            for k, vals in jac["rec"].items():
                if k == "time":
                    continue
                a, b = np.asarray(vals), np.asarray(eco["rec"][k])
                worst = max(worst, float(np.max(np.abs(a - b)))) if a.shape == b.shape \
                    else float("inf")
            fw, fc = _best(jac["direct"]), _best(jac["direct"], "cpu")
            rows = [("direct math (Jacobi floor)", fw, fc),
                    ("ours, orchestrator master", _best(jac["cosim"]),
                     _best(jac["cosim"], "cpu")),
                    ("ours, compiled master (fastloop)", _best(jac["compiled"]),
                     _best(jac["compiled"], "cpu")),
                    ("ecospy: step(10), then 15 get_real", eco["wall"], eco["cpu"])]
            out(f"  {'':<50} {'us/step':>8} {'(cpu)':>7} {'overhead':>9} {'(cpu)':>7}")
            for label, w, c in rows:
                ov = "" if label.startswith("direct") else \
                    f"{_us(w - fw, n, 1):>9.1f} {_us(c - fc, n, 1):>7.1f}"
                out(f"  {label:<50} {_us(w, n, 1):>8.1f} {_us(c, n, 1):>7.1f} {ov}")
            walls = sorted(_us(r["wall"], n, 1) for r in good_e)
            out(f"  ecospy's {len(walls)} runs: {', '.join(f'{w:.0f}' for w in walls)} us/step "
                "(wall; its step time varies strongly between runs, ours within a few %: "
                "the best run is compared)")
            out(f"  both record the plant state and tau (15 signals) every 0.1 s; "
                f"overhead = us/step - the direct floor; {stop} s simulated, {n} steps; "
                f"max |ours - ecospy| = {worst:.3g} over the plant states and tau (ecos "
                "advances t += h, so reference and disturbance see times differing in the last "
                "bits); ecospy's CPU time includes its worker threads")
            results["ecos"].update(maxdiff=worst, floor=(fw, fc), steps=n,
                                   ours=(_best(jac["cosim"]), _best(jac["cosim"], "cpu")),
                                   compiled=(_best(jac["compiled"]),
                                             _best(jac["compiled"], "cpu")),
                                   ecos=(eco["wall"], eco["cpu"]))

    if "memory" in sections:
        memory(results, quick, out)

    targets(results, Ns, stops, out)
    if "native" in sections:      # issue 10: pythonfmu vs all-native formation, the C loop
        from benchmarks import native_speed

        native_speed.section([2, 16], 50.0 if quick else 200.0, 2 if quick else repeat, out)
    out(f"\nbenchmark wall time {time.perf_counter() - wall0:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=str))
    return 0


def scaling(results, plants, stops, repeat, out):
    """N = 4 and N = 64 over the same simulated time, in alternating worker processes."""
    stop = stops[64]
    out(f"\n4. scaling: us per vehicle-step at N = 4 and N = 64 ({stop} s simulated each, "
        "alternating workers, best of the runs)")
    out(f"  {'plant':<7} {'master':<10} {'N = 4':>8} {'N = 64':>8} {'ratio':>6}   (cpu; wall)")
    for plant in plants:
        runs = {4: [], 64: []}
        for _ in range(repeat):
            for N in (4, 64):
                r = _spawn({"kind": "table", "N": N, "stop": stop, "plant": plant, "repeat": 1,
                            "direct": False})
                if "error" not in r:
                    runs[N].append(r)
        res = {}
        for label, key in (("default", "cosim"), ("compiled", "compiled")):
            per = {}
            for N in (4, 64):
                if not runs[N]:
                    continue
                rs = runs[N]
                n, v = rs[0]["steps"], rs[0]["vehicles"]
                per[N] = (min(_us(x[key][0]["cpu"], n, v) for x in rs),
                          min(_us(x[key][0]["wall"], n, v) for x in rs))
            if 4 in per and 64 in per:
                res[label] = per
                out(f"  {plant:<7} {label:<10} {per[4][0]:>8.1f} {per[64][0]:>8.1f} "
                    f"{per[64][0] / per[4][0]:>6.2f}   ({per[4][1]:.1f}, {per[64][1]:.1f}: "
                    f"{per[64][1] / per[4][1]:.2f})")
        results["scaling"][plant] = res


def memory(results, quick, out):
    out("\n6. recorder memory (tracemalloc peak of a run, N = 4, all outputs)")
    variants = [{"step": 0.01, "output_interval": 0.1, "stop": 10},
                {"step": 0.005, "output_interval": 0.1, "stop": 10},
                {"step": 0.0025, "output_interval": 0.1, "stop": 10},
                {"step": 0.01, "output_interval": 0.05, "stop": 10},
                {"step": 0.01, "output_interval": 0.1, "stop": 20}]
    if quick:
        variants = variants[:2] + variants[3:4]
    out(f"  {'h':>7} {'interval':>8} {'stop':>5} {'steps':>6} {'rows':>5} | {'peak MB':>8} "
        f"{'table MB':>8}")
    for var in variants:
        res = _spawn({"kind": "memory", "N": 4, **var})
        results["memory"].append(res)
        if "error" in res:
            out(f"  ERROR {res['error']}")
            continue
        out(f"  {var['step']:>7g} {var['output_interval']:>8g} {var['stop']:>5g} "
            f"{res['steps']:>6} {res['rows']:>5} | {res['peak_mb']:>8.2f} {res['table_mb']:>8.2f}")
    out("  peak MB: traced Python/numpy allocations from instantiation to the end of the run; "
        "table MB: the recorder's in-memory copy (rows x columns x 8 B, capped at 512 MB, "
        "then thinned)")


def targets(results, Ns, stops, out):
    out("\n7. targets of issue 5 (this run; judged on CPU time, wall in brackets: the machine "
        "is shared)")
    py = results["tables"].get("python", [])

    def row(rows, N, note=None):
        for r in rows:
            if "error" not in r and r["spec"]["N"] == N and r["spec"].get("note") == note:
                return r
        return None

    def us_of(r, key="cpu", which="cosim"):
        return _us(_best(r[which], key), r["steps"], r["vehicles"])

    def line(name, ok, text):
        out(f"  [{'met ' if ok else 'MISS'}] {name}: {text}")

    r4 = row(py, 4)
    if r4:
        rc = _best(r4["cosim"], "cpu") / _best(r4["direct"], "cpu")
        rw = _best(r4["cosim"]) / _best(r4["direct"])
        rk = _best(r4["compiled"], "cpu") / _best(r4["direct"], "cpu") if r4.get("compiled") \
            else float("nan")
        over = us_of(r4) - us_of(r4, which="direct")
        line("co-simulation/direct <= 1.5 at N = 4", rc <= 1.5,
             f"{rc:.2f} ({rw:.2f}); compiled master {rk:.2f}" +
             ("" if rc <= 1.5 else f"; {rc / 1.5 - 1:.0%} over: the FMI layer costs "
              f"{over:.1f} us per vehicle-step on a {us_of(r4, which='direct'):.1f} us floor, "
              f"1.5 would allow {0.5 * us_of(r4, which='direct'):.1f}"))
        nat = row(results["tables"].get("native", []), 4)
        if nat:
            rn = _best(nat["cosim"], "cpu") / _best(r4["direct"], "cpu")
            rnk = _best(nat["compiled"], "cpu") / _best(r4["direct"], "cpu") \
                if nat.get("compiled") else float("nan")
            out(f"         with NativeAuvPlant: {rn:.2f}, compiled master {rnk:.2f} (against "
                "the all-Python direct floor)")
    e = results.get("ecos") or {}
    if "ours" in e:
        n = e["steps"]
        fo = _us(e["ours"][1] - e["floor"][1], n, 1)
        fk = _us(e["compiled"][1] - e["floor"][1], n, 1)
        fe = _us(e["ecos"][1] - e["floor"][1], n, 1)
        fow = _us(e["ours"][0] - e["floor"][0], n, 1)
        few = _us(e["ecos"][0] - e["floor"][0], n, 1)
        line("our master's overhead below ecospy's (1 vehicle, Jacobi, same FMUs)", fo < fe,
             f"ours {fo:.1f} ({fow:.1f}) us/step, compiled {fk:.1f}, ecospy {fe:.1f} ({few:.1f})")
    sc = (results.get("scaling") or {}).get("python", {})
    if "default" in sc:
        per = sc["default"]
        k, kw = per[64][0] / per[4][0], per[64][1] / per[4][1]
        kc = sc["compiled"][64][0] / sc["compiled"][4][0] if "compiled" in sc else float("nan")
        line("per-vehicle-step cost at N = 64 within 1.2x of N = 4", k <= 1.2,
             f"{per[64][0]:.1f} vs {per[4][0]:.1f} us/veh-step = {k:.2f}x ({kw:.2f}x); "
             f"compiled master {kc:.2f}x; both {stops[64]} s simulated")
    mem = [m for m in results["memory"] if "error" not in m]
    same_rows = [m for m in mem if m["spec"]["output_interval"] == 0.1 and m["spec"]["stop"] == 10]
    if len(same_rows) >= 2:
        tabs = [m["table_mb"] for m in same_rows]
        peaks = [m["peak_mb"] for m in same_rows]
        ok = max(tabs) == min(tabs) and max(peaks) <= 1.1 * min(peaks) + 0.5
        steps = ", ".join(str(m["steps"]) for m in same_rows)
        line("recording memory bounded by the output interval, not the step count", ok,
             f"{steps} steps at the same interval: table {min(tabs):.2f} MB each, traced peak "
             f"{min(peaks):.2f}-{max(peaks):.2f} MB")


if __name__ == "__main__":
    sys.exit(main())
