"""Candidate engines for the all-native formation (issue 10 item 5): the same system run by OSP
libcosim (libcosimpy, in process) and as one fmu-manipulation-toolbox container FMU
(``fmucontainer``; its C loop steps the embedded FMUs), timed like our master's loop (stepping
only: instantiation and initialization excluded; nothing recorded, so these are lower bounds of
what a run with recording costs in each).

    python -m benchmarks.engines [--followers 2,16] [--stop 200]

Each is printed as us per vehicle-step (wall and CPU) next to our compiled loop on the same
system (with its recording) and the Python master.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SCEN = ROOT / "scenarios" / "formation_native.toml"
NS = 1_000_000_000


def _system(N, stop, master="auto"):
    from pppauv_cosim.execution.run import setup

    return setup(SCEN, [f"simulation.stop={stop}", f"formation.followers={N}",
                        f'simulation.master="{master}"'])


def _settings(system):
    for name, inst in system.instances.items():
        for s in inst.parameters + inst.starts:
            yield name, s.var.name, s.value


def run_libcosim(system):
    """(wall, cpu) of ``n_steps`` libcosim steps (fixed-step, its default algorithm)."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    sim = system.simulation
    ex = CosimExecution.from_step_size(round(sim.step * NS))
    keep = []
    for name, inst in system.instances.items():
        sl = CosimLocalSlave(str(inst.fmu.path), name)
        keep.append(sl)
        ex.add_local_slave(sl)
    vrs = {}
    for info in ex.slave_infos():
        vrs[info.name.decode()] = (info.index, {v.name.decode(): v.reference
                                                for v in ex.slave_variables(info.index)})
    for name, var, val in _settings(system):
        idx, names = vrs[name]
        vr = names[var]
        if isinstance(val, bool):
            ex.boolean_initial_value(idx, vr, val)
        elif isinstance(val, int):
            ex.integer_initial_value(idx, vr, val)
        elif isinstance(val, float):
            ex.real_initial_value(idx, vr, val)
        else:
            ex.string_initial_value(idx, vr, val)
    for c in system.connections:
        if c.gain != 1.0 or c.offset != 0.0:
            raise RuntimeError("libcosim's C API connects without gain")
        si, sn = vrs[c.src]
        di, dn = vrs[c.dst]
        fn = {"Real": ex.connect_real_variables, "Boolean": ex.connect_boolean_variables}.get(
            c.src_var.type, ex.connect_integer_variables)
        fn(si, sn[c.src_var.name], di, dn[c.dst_var.name])
    ex.step(1)      # initialization happens at the first step: time the others
    n = sim.n_steps - 1
    c0, w0 = time.process_time(), time.perf_counter()
    ok = ex.step(n)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    if not ok:
        raise RuntimeError("libcosim step failed")
    return wall * sim.n_steps / n, cpu * sim.n_steps / n


def build_container(system, folder: Path) -> Path:
    """The system as one container FMU (fmucontainer, JSON description)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, inst in system.instances.items():
        src = Path(inst.fmu.path)
        dst = folder / src.name
        if not dst.exists():
            shutil.copy(src, dst)
        paths[name] = src.name
    links = []
    for c in system.connections:
        if c.gain != 1.0 or c.offset != 0.0:
            raise RuntimeError("the container links without gain")
        links.append([c.src, c.src_var.name, c.dst, c.dst_var.name])
    start = [[n, v, val] for n, v, val in _settings(system)]
    desc = {"name": "formation.fmu", "step_size": system.simulation.step,
            "auto_link": False, "auto_input": False, "auto_output": False,
            "fmu": list(system.instances), "path": paths, "link": links, "start": start,
            "output": [[system.vehicles[0].plant, "x", "leader_x"]]}
    (folder / "formation.json").write_text(json.dumps(desc))
    exe = shutil.which("fmucontainer") or str(Path(sys.executable).with_name("fmucontainer"))
    r = subprocess.run([exe, "-container", "formation.json", "-fmu-directory", str(folder)],
                       cwd=folder, capture_output=True, text=True)
    out = folder / "formation.fmu"
    if r.returncode != 0 or not out.exists():
        raise RuntimeError("fmucontainer failed: " + " ".join((r.stdout + r.stderr).split())[-400:])
    return out


def run_container(system, fmu: Path):
    """(wall, cpu) of n_steps doStep calls of the container FMU (fmpy, one call per step)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    d = extract(str(fmu))
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="container")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    sim = system.simulation
    h, n = sim.step, sim.n_steps
    do = s.fmu._functions["fmi2DoStep"] if hasattr(s, "fmu") else s._functions["fmi2DoStep"]
    comp = s.component
    c0, w0 = time.process_time(), time.perf_counter()
    for m in range(n):
        st = do(comp, m * h, h, 1)
        if st > 1:
            raise RuntimeError(f"container doStep returned {st} at step {m}")
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    s.terminate()
    s.freeInstance()
    return wall, cpu


def run_ours(system, record=True):
    from benchmarks.instrument import run_master

    m, _ = run_master(system, record=record)
    return m.loop_wall, m.loop_cpu, m.loop_kind


def worker(spec):
    system = _system(spec["N"], spec["stop"], spec.get("master", "auto"))
    n, v = system.simulation.n_steps, len(system.vehicles)
    what = spec["engine"]
    try:
        if what == "libcosim":
            wall, cpu = run_libcosim(system)
            note = "libcosimpy in process, no observer"
        elif what == "container":
            folder = Path(tempfile.mkdtemp(prefix="pppauv-container-"))
            fmu = build_container(system, folder)
            wall, cpu = run_container(system, fmu)
            note = "fmucontainer FMU, default (parallel) schedule, one output"
        elif what == "ours-norec":
            wall, cpu, kind = run_ours(system, record=False)
            note = f"pppauv-cosim {kind} master, no recorder (the samples' gets still made)"
        else:
            wall, cpu, kind = run_ours(system)
            note = f"pppauv-cosim {kind} master, all signals recorded every 0.1 s"
    except Exception as exc:  # noqa: BLE001 - printed as the engine's result
        return {"spec": spec, "error": f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}"}
    return {"spec": spec, "wall": wall, "cpu": cpu, "steps": n, "vehicles": v, "note": note}


def _spawn(spec):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
    r = subprocess.run([sys.executable, "-m", "benchmarks.engines", "--worker", json.dumps(spec)],
                       capture_output=True, text=True, cwd=str(ROOT), env=env, timeout=3600)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        return {"spec": spec, "error": " ".join((r.stdout + r.stderr).split())[-300:]}
    return json.loads(lines[-1])


def compare(Ns, stop, out=print, repeat=2):
    rows = []
    for N in Ns:
        for engine, master in (("ours", "compiled"), ("ours-norec", "compiled"), ("ours", "python"),
                               ("libcosim", None), ("container", None)):
            best = None
            for _ in range(repeat if engine != "container" else 1):
                res = _spawn({"engine": engine, "N": N, "stop": stop, "master": master or "auto"})
                if "error" in res or best is None or res["cpu"] < best["cpu"]:
                    best = res
                if "error" in res:
                    break
            rows.append(best)
            label = engine if master is None else f"{engine} ({master})"
            if "error" in best:
                out(f"  N = {N:>2}  {label:<18} ERROR {best['error']}")
                continue
            us = 1e6 / best["steps"] / best["vehicles"]
            out(f"  N = {N:>2}  {label:<18} {best['wall'] * us:>8.2f} {best['cpu'] * us:>8.2f}   "
                f"{best['note']}")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.engines")
    ap.add_argument("--followers", default="2,16")
    ap.add_argument("--stop", type=float, default=200.0)
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return 0
    print(f"engines on scenarios/formation_native.toml, {args.stop:g} s, h = 0.01 s: loop time "
          "per vehicle-step [us] (wall, CPU), best of 2")
    compare([int(x) for x in args.followers.split(",")], args.stop)
    return 0


if __name__ == "__main__":
    sys.exit(main())
