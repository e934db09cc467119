"""Third-party FMI hosts for the interoperability tests: a checked System (or an .ssp file) run by
ecospy (ecos, in-process or out-of-process proxyfmu) and by libcosimpy (OSP libcosim), sampled
like our recorder (t0 and every ``record_every`` steps), and compared with our results.

Both hosts are Jacobi fixed-step masters; compare them with ``algorithm = "jacobi"``.
"""
from __future__ import annotations

import importlib
import os
import shutil
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

ONE_AUV = {
    "name": "one_auv",
    "simulation": {"stop": 20.0, "step": 0.01, "algorithm": "jacobi", "output_interval": 0.1},
    "fmus": {"plant": "builtin:AuvPlant", "controller": "builtin:PPController",
             "reference": "builtin:FormationReference", "disturbance": "builtin:OceanDisturbance"},
    "instances": {
        "auv": {"fmu": "plant", "parameters": {"x0": 52.0, "y0": 10.0, "z0": 3.0, "psi0": 0.5},
                "start": {"current_speed": 0.2, "current_direction": 0.5235987755982988}},
        "auv_ctrl": {"fmu": "controller"},
        "auv_ref": {"fmu": "reference", "parameters": {"side": 0}},
        "auv_dist": {"fmu": "disturbance", "parameters": {"profile": "paper63"}},
    },
    "connect_by_name": [{"from": "auv_ref", "to": "auv_ctrl"}, {"from": "auv", "to": "auv_ctrl"},
                        {"from": "auv_ctrl", "to": "auv"}, {"from": "auv_dist", "to": "auv"}],
}


def need(module: str):
    """Import a host or skip with the reason (e.g. ecospy without Debian's libtbb12)."""
    try:
        return importlib.import_module(module)
    except Exception as exc:  # ImportError, OSError: libtbb.so.12 missing, ...
        hint = " (apt-get install libtbb12)" if "libtbb" in str(exc) else ""
        pytest.skip(f"{module} is not importable here: {type(exc).__name__}: {exc}{hint}")


def signal_list(system):
    """(instance, variable, kind) of every recorded Real/Integer signal."""
    out = []
    for s in system.signals:
        k = {"Real": "R", "Integer": "I", "Enumeration": "I"}.get(s.var.type)
        if k:
            out.append((s.instance, s.var.name, k))
    return out


def _settings(system):
    for name, inst in system.instances.items():
        for s in inst.parameters + inst.starts:
            yield name, s.var.name, s.value


# ------------------------------------------------------------------------------------ ecos

def ecos_structure(system, uri=None):
    """An EcosSimulationStructure of the system; ``uri(path) -> str`` rewrites FMU locations
    (e.g. to proxyfmu://localhost?file=...). Parameters and input starts form the parameter set
    'initial' (ecos applies it in initialization mode)."""
    ecospy = need("ecospy")
    ss = ecospy.EcosSimulationStructure()
    for name, inst in system.instances.items():
        p = str(inst.fmu.path)
        ss.add_model(name, uri(p) if uri else p)
    for c in system.connections:
        a, b = f"{c.src}::{c.src_var.name}", f"{c.dst}::{c.dst_var.name}"
        if c.src_var.type == "Real":
            if c.gain != 1.0 or c.offset != 0.0:
                ss.make_real_connection(a, b, modifier=lambda x, g=c.gain, o=c.offset: g * x + o)
            else:
                ss.make_real_connection(a, b)
        elif c.src_var.type == "Boolean":
            ss.make_bool_connection(a, b)
        else:
            ss.make_int_connection(a, b)
    params = {f"{n}::{v}": val for n, v, val in _settings(system)}
    if params:
        ss.add_parameter_set("initial", params)
    return ss, bool(params)


def ecos_sample(sim, signals, n_steps, record_every):
    rows = [[sim.get_time()] + _ecos_row(sim, signals)]
    for m in range(1, n_steps + 1):
        sim.step()
        if m % record_every == 0 or m == n_steps:
            rows.append([sim.get_time()] + _ecos_row(sim, signals))
    return _series(rows, signals)


def _ecos_row(sim, signals):
    return [sim.get_real(f"{i}::{v}") if k == "R" else float(sim.get_integer(f"{i}::{v}"))
            for i, v, k in signals]


def run_ecos(system, uri=None):
    """Run the system in ecos (Jacobi, the scenario's step); the sampled series."""
    ecospy = need("ecospy")
    ecospy.EcosLib.set_log_level("warn")
    ss, has_params = ecos_structure(system, uri)
    sim = ecospy.EcosSimulation(structure=ss, step_size=system.simulation.step)
    try:
        sim.init(start_time=system.simulation.start,
                 parameter_set="initial" if has_params else None)
        return ecos_sample(sim, signal_list(system), system.simulation.n_steps,
                           system.simulation.record_every)
    finally:
        sim.terminate()
        sim.free()
        ss.free()


def run_ecos_ssp(ssp, system, parameter_set="initial"):
    """Run an .ssp file in ecos; sample the signals of ``system`` (the same scenario)."""
    ecospy = need("ecospy")
    ecospy.EcosLib.set_log_level("warn")
    sim = ecospy.EcosSimulation(ssp_path=str(ssp), step_size=system.simulation.step)
    try:
        sim.init(start_time=system.simulation.start, parameter_set=parameter_set)
        return ecos_sample(sim, signal_list(system), system.simulation.n_steps,
                           system.simulation.record_every)
    finally:
        sim.terminate()
        sim.free()


# ---------------------------------------------------------------------------------- libcosim

NS = 1_000_000_000


def _cosim():
    need("libcosimpy")
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)   # libcosim logs debug lines to stdout by default


def _cosim_vrs(ex):
    out = {}
    for info in ex.slave_infos():
        out[info.name.decode()] = (info.index, {v.name.decode(): v.reference
                                                for v in ex.slave_variables(info.index)})
    return out


def cosim_sample(ex, signals, n_steps, record_every):
    from libcosimpy.CosimObserver import CosimObserver

    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    vrs = _cosim_vrs(ex)
    groups = {}
    for j, (i, v, k) in enumerate(signals):
        idx, names = vrs[i]
        groups.setdefault((idx, k), []).append((j, names[v]))

    def row():
        vals = [0.0] * len(signals)
        for (idx, k), lst in groups.items():
            refs = [vr for _, vr in lst]
            got = (obs.last_real_values(idx, refs) if k == "R"
                   else obs.last_integer_values(idx, refs))
            for (j, _), x in zip(lst, got):
                vals[j] = float(x)
        return [ex.status().current_time / NS] + vals

    rows = []
    for m in range(1, n_steps + 1):
        assert ex.step(1), f"libcosim step {m} failed"
        # (the last-value observer has values only after the first step: t0 is not sampled)
        if m % record_every == 0 or m == n_steps:
            rows.append(row())
    return _series(rows, signals)


def run_cosim(system):
    """Run the system in libcosim (fixed step, Jacobi); the sampled series (without t0)."""
    _cosim()
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave

    sim = system.simulation
    step_ns = round(sim.step * NS)
    assert abs(step_ns / NS - sim.step) < 1e-15, "the step is not a whole number of ns"
    ex = CosimExecution.from_step_size(step_ns)
    slaves = []
    for name, inst in system.instances.items():
        sl = CosimLocalSlave(str(inst.fmu.path), name)
        slaves.append(sl)
        ex.add_local_slave(sl)
    vrs = _cosim_vrs(ex)
    for name, var, val in _settings(system):
        idx, names = vrs[name]
        vr = names[var]
        if isinstance(val, bool):
            ok = ex.boolean_initial_value(idx, vr, val)
        elif isinstance(val, int):
            ok = ex.integer_initial_value(idx, vr, val)
        elif isinstance(val, float):
            ok = ex.real_initial_value(idx, vr, val)
        else:
            ok = ex.string_initial_value(idx, vr, val)
        assert ok, f"libcosim refused the initial value {name}.{var} = {val!r}"
    for c in system.connections:
        assert c.gain == 1.0 and c.offset == 0.0, "the libcosim C API connects without gain"
        si, sn = vrs[c.src]
        di, dn = vrs[c.dst]
        fn = {"Real": ex.connect_real_variables, "Boolean": ex.connect_boolean_variables}.get(
            c.src_var.type, ex.connect_integer_variables)
        assert fn(si, sn[c.src_var.name], di, dn[c.dst_var.name]) == 0, c.key
    return cosim_sample(ex, signal_list(system), sim.n_steps, sim.record_every), (ex, slaves)


def run_cosim_ssp(ssp, system):
    """Run an .ssp file in libcosim (its step from the OSP annotation of the DefaultExperiment)."""
    _cosim()
    from libcosimpy.CosimExecution import CosimExecution

    ex = CosimExecution.from_ssp_file(str(ssp))
    sim = system.simulation
    return cosim_sample(ex, signal_list(system), sim.n_steps, sim.record_every), ex


# ------------------------------------------------------------- a Jacobi loop with host time

#: how a master computes the times of its doStep calls (communication point t_m, step h_m)
TIME_ARITHMETIC = {
    "ours": "t_m = start + m*h, h_m = h (pppauv_cosim.execution.master)",
    "ecos": "t_(m+1) = t_m + h (accumulated), h_m = h",
    "libcosim": "integer nanoseconds: t_m = (m*h_ns)/1e9, h_m = t_(m+1) - t_m",
}


def _times(mode, start, h, m):
    if mode == "ours":
        return start + m * h, h
    if mode == "libcosim":
        h_ns = round(h * NS)
        s_ns = round(start * NS)
        a, b = (s_ns + m * h_ns) / NS, (s_ns + (m + 1) * h_ns) / NS
        return a, b - a
    raise ValueError(mode)


def jacobi_loop(system, mode):
    """A plain Jacobi loop on fmpy's FMU2Slave with the time arithmetic of ``mode`` (see
    TIME_ARITHMETIC); initialization: parameters and starts in initialization mode, the
    connections propagated until nothing changes, exit, propagate once more."""
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave

    sim = system.simulation
    slaves, dirs = {}, []
    for name, inst in system.instances.items():
        d = extract(str(inst.fmu.path))
        dirs.append(d)
        f = FMU2Slave(guid=inst.fmu.guid, unzipDirectory=d,
                      modelIdentifier=inst.fmu.model_identifier, instanceName=name)
        f.instantiate()
        f.setupExperiment(startTime=sim.start)
        f.enterInitializationMode()
        for s in inst.parameters + inst.starts:
            v = s.value
            setter = (f.setBoolean if isinstance(v, bool) else f.setInteger if isinstance(v, int)
                      else f.setReal if isinstance(v, float) else f.setString)
            setter([s.var.vr], [v])
        slaves[name] = f

    def get(inst, var):
        f = slaves[inst]
        return (f.getReal([var.vr])[0] if var.type == "Real"
                else float(f.getInteger([var.vr])[0]))

    def transfer():
        vals = [(c, get(c.src, c.src_var)) for c in system.connections]
        for c, v in vals:
            f = slaves[c.dst]
            if c.dst_var.type == "Real":
                f.setReal([c.dst_var.vr], [c.gain * v + c.offset])
            else:
                f.setInteger([c.dst_var.vr], [int(v)])
        return [v for _, v in vals]

    prev = None
    for _ in range(len(slaves) + 2):
        now = transfer()
        if now == prev:
            break
        prev = now
    for f in slaves.values():
        f.exitInitializationMode()
    transfer()
    sig = signal_list(system)
    var = {(i, v): system.instances[i].fmu.variables[v] for i, v, _ in sig}

    def row(t):
        return [t] + [get(i, var[(i, v)]) for i, v, _ in sig]

    rows = [row(sim.start)]
    t = sim.start
    for m in range(sim.n_steps):
        if mode == "ecos":
            tm, hm = t, sim.step
        else:
            tm, hm = _times(mode, sim.start, sim.step, m)
        for f in slaves.values():
            f.doStep(tm, hm)
        t = tm + hm
        transfer()
        if (m + 1) % sim.record_every == 0 or m + 1 == sim.n_steps:
            rows.append(row(t))
    for f in slaves.values():
        f.terminate()
        f.freeInstance()
    for d in dirs:
        shutil.rmtree(d, ignore_errors=True)
    return _series(rows, sig)


# ------------------------------------------------------------------------------------ compare

def _series(rows, signals):
    a = np.array(rows, dtype=float)
    out = {"time": a[:, 0]}
    for j, (i, v, _) in enumerate(signals):
        out[f"{i}.{v}"] = a[:, j + 1]
    return out


def compare(ours: dict, theirs: dict, names=None, t_tol=1e-9):
    """Max |difference| and max |difference| / max(|x|, 1) over the common sample times and the
    given signals (default: all of theirs). Returns (abs, rel, worst signal, n samples)."""
    t_o, t_t = np.asarray(ours["time"]), np.asarray(theirs["time"])
    idx_o, idx_t = [], []
    j = 0
    for i, t in enumerate(t_t):
        while j < len(t_o) and t_o[j] < t - t_tol:
            j += 1
        if j < len(t_o) and abs(t_o[j] - t) <= t_tol:
            idx_o.append(j)
            idx_t.append(i)
    assert len(idx_t) >= 2, "no common sample times"
    mabs = mrel = 0.0
    worst = None
    for n in names or [k for k in theirs if k != "time"]:
        a = np.asarray(ours[n], dtype=float)[idx_o]
        b = np.asarray(theirs[n], dtype=float)[idx_t]
        d = np.abs(a - b)
        r = d / np.maximum(np.abs(a), 1.0)
        if d.max() > mabs:
            mabs = float(d.max())
        if r.max() > mrel:
            mrel, worst = float(r.max()), n
    return mabs, mrel, worst, len(idx_t)


# ------------------------------------------------------------------------------ proxyfmu env

def libpython() -> str:
    return os.path.join(sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("LDLIBRARY"))


def proxy_env_and_dir(tmp: Path):
    """(env, cwd) for an out-of-process ecos run: the wheel's proxyfmu copied executable into
    ``tmp`` (ecos looks for ./proxyfmu first; the wheel's copy lacks the execute bit),
    libpython preloaded and the venv's site-packages on PYTHONPATH (the proxy is a C++ process
    that loads the pythonfmu binaries)."""
    ecospy = need("ecospy")
    src = Path(ecospy.__file__).parent / "binaries" / "proxyfmu"
    if not src.exists():
        pytest.skip(f"ecospy ships no proxyfmu binary ({src})")
    dst = tmp / "proxyfmu"
    shutil.copy2(src, dst)
    dst.chmod(0o755)
    env = dict(os.environ)
    env["LD_PRELOAD"] = libpython()
    site = sysconfig.get_paths()["purelib"]
    env["PYTHONPATH"] = os.pathsep.join([site, str(Path(__file__).resolve().parents[1])] +
                                        [p for p in [env.get("PYTHONPATH")] if p])
    return env, tmp


def finite_series(s: dict) -> bool:
    return all(np.all(np.isfinite(np.asarray(v, dtype=float))) for v in s.values())


def python_exe() -> str:
    return sys.executable



# ------------------------------------------------------------------ child: ecos out of process

def _proxy_child(scenario_json: str, out_json: str) -> None:
    """``python host_util.py proxy SCENARIO.json OUT.json``: run the scenario in ecos with every
    FMU behind proxyfmu (one C++ proxy process per instance); write the series and timings."""
    import json
    import time

    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root))
    from pppauv_cosim.execution.run import setup

    system = setup(json.loads(Path(scenario_json).read_text()))
    t0 = time.perf_counter()
    ecospy = need("ecospy")
    ecospy.EcosLib.set_log_level("warn")
    ss, has_params = ecos_structure(system, uri=lambda p: f"proxyfmu://localhost?file={p}")
    sim = ecospy.EcosSimulation(structure=ss, step_size=system.simulation.step)
    sim.init(start_time=system.simulation.start, parameter_set="initial" if has_params else None)
    t1 = time.perf_counter()
    series = ecos_sample(sim, signal_list(system), system.simulation.n_steps,
                         system.simulation.record_every)
    t2 = time.perf_counter()
    sim.terminate()
    sim.free()
    ss.free()
    out = {"series": {k: [float(x) for x in v] for k, v in series.items()},
           "startup_s": t1 - t0, "us_per_step": 1e6 * (t2 - t1) / system.simulation.n_steps,
           "n_steps": system.simulation.n_steps}
    Path(out_json).write_text(json.dumps(out))
    sys.stdout.flush()
    os._exit(0)   # pythonfmu's finalization heap corruption must not fail the run (HOSTS.md)


if __name__ == "__main__":
    if sys.argv[1:2] == ["proxy"]:
        _proxy_child(sys.argv[2], sys.argv[3])
