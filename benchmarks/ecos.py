"""The same closed loop run by ecospy (Vico's ecos, in-process, fixed-step Jacobi) on the same
FMU files: a second master for comparison.

:func:`run_ecos` builds an ``EcosSimulationStructure`` from a checked
:class:`pppauv_cosim.setup.system.System` (every instance, its parameter and start-value settings as a
parameter set, every connection), steps it ``record_every`` steps at a time (one call into C++
per chunk) and samples the plant states and τ after each chunk (the signals the benchmark
compares). ecospy needs Debian's ``libtbb12``.
"""
from __future__ import annotations

import time

from .direct import ETA, NU, TAU


def _ident(inst, var):
    return f"{inst}::{var}"


def run_ecos(system):
    """Returns (wall seconds of the stepping, cpu seconds, samples dict, info dict)."""
    from ecospy import EcosSimulation, EcosSimulationStructure

    sim_spec = system.simulation
    ss = EcosSimulationStructure()
    for name, inst in system.instances.items():
        ss.add_model(name, str(inst.fmu.path))
    for c in system.connections:
        src, dst = _ident(c.src, c.src_var.name), _ident(c.dst, c.dst_var.name)
        if c.src_var.type != "Real":
            ss.make_int_connection(src, dst) if c.src_var.type == "Integer" else \
                ss.make_bool_connection(src, dst)
        elif c.gain != 1.0 or c.offset != 0.0:
            g, o = c.gain, c.offset
            ss.make_real_connection(src, dst, modifier=lambda x, g=g, o=o: g * x + o)
        else:
            ss.make_real_connection(src, dst)
    params = {}
    for name, inst in system.instances.items():
        for st in list(inst.parameters) + list(inst.starts):
            v = st.value
            if st.var.type == "Real":
                v = float(v)
            elif st.var.type == "Boolean":
                v = bool(v)
            elif st.var.type in ("Integer", "Enumeration"):
                v = int(v)
            params[_ident(name, st.var.name)] = v
    ss.add_parameter_set("scenario", params)
    sim = EcosSimulation(structure=ss, step_size=sim_spec.step)
    if not sim.init(start_time=sim_spec.start, parameter_set="scenario"):
        raise RuntimeError("ecos: init failed")
    pairs = []
    for v in system.vehicles:
        pairs += [(f"{v.plant}.{n}", _ident(v.plant, n)) for n in ETA + NU]
        pairs += [(f"{v.controller}.{n}", _ident(v.controller, n)) for n in TAU]
    rec = {"time": [sim.get_time()]}
    for key, _ in pairs:
        rec[key] = []
    get = sim.get_real

    def sample():
        for key, ident in pairs:
            rec[key].append(get(ident))

    sample()
    n, every = sim_spec.n_steps, sim_spec.record_every
    done = 0
    cpu0 = time.process_time()
    wall0 = time.perf_counter()
    while done < n:
        k = min(every, n - done)
        sim.step(k)
        done += k
        rec["time"].append(sim.get_time())
        sample()
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    t_end = sim.get_time()
    sim.terminate()
    sim.free()
    return wall, cpu, rec, {"t_end": t_end, "samples": len(rec["time"])}
