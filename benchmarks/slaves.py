"""The formation loop with the FMUs' Python slave classes called directly, without FMI.

The same objects pythonfmu creates inside the FMUs (``fmu_src/models``: AuvPlant, PPController,
FormationReference, OceanDisturbance), driven in-process by Python calls of the methods that
pythonfmu's C layer calls (``set_real``, ``do_step``, ``get_real``), in the master's
Gauss–Seidel order. Between the direct math (benchmarks/direct.py) and the co-simulation it
isolates what the slave layer itself costs: attribute I/O, the per-step checks, the outputs the
closed loop does not use (e.g. the plant's η̇, the controller's diagnostics). What the
co-simulation costs on top of it is pythonfmu's C glue, ctypes and the master.

Only for the built-in Python FMUs of a formation scenario (every instance's FMU must be one of
them). The model modules are imported from fmu_src/models under their own names (the FMUs
import hashed copies, so nothing is shared with FMUs loaded in the same process).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT / "fmu_src" / "models", ROOT / "fmu_src"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from .direct import ETA, NU, TAU  # noqa: E402

_CLASSES = {"AuvPlant": ("pppauv_auv_plant", "AuvPlant"),
            "PPController": ("pppauv_pp_controller", "PPController"),
            "FormationReference": ("pppauv_formation_reference", "FormationReference"),
            "OceanDisturbance": ("pppauv_ocean_disturbance", "OceanDisturbance")}


def supported(system) -> bool:
    return all(i.fmu.model_name in _CLASSES and i.fmu.builtin for i in system.instances.values())


def _make(inst):
    import importlib

    mod, cls = _CLASSES[inst.fmu.model_name]
    slave = getattr(importlib.import_module(mod), cls)(instance_name=inst.name, resources=None)
    for st in list(inst.parameters) + list(inst.starts):
        setattr(slave, st.var.name, st.value)
    return slave


class SlaveLoop:
    """``SlaveLoop(system).run() -> (wall, samples)``; samples as DirectLoop's."""

    def __init__(self, system):
        if not supported(system):
            raise ValueError("SlaveLoop runs the built-in pythonfmu models only")
        self.system = system
        sim = system.simulation
        self.t0, self.h, self.n, self.every = sim.start, sim.step, sim.n_steps, sim.record_every
        self.slaves = {name: _make(inst) for name, inst in system.instances.items()}
        # connections grouped as the master groups them: per destination, per source
        self.links = {}
        for c in system.connections:
            key = (c.dst, c.src)
            src_vrs, dst_vrs = self.links.setdefault(key, ([], []))
            src_vrs.append(c.src_var.vr)
            dst_vrs.append(c.dst_var.vr)
        self.order = list(system.order)

    def _pull(self, dst):
        d = self.slaves[dst]
        for (dd, src), (svrs, dvrs) in self.links.items():
            if dd == dst:
                d.set_real(dvrs, self.slaves[src].get_real(svrs))

    def _initialize(self):
        t0 = self.t0
        stop = t0 + self.n * self.h
        for name in self.order:
            s = self.slaves[name]
            s.setup_experiment(t0, stop)
            s.enter_initialization_mode()
        for _ in range(3):
            for name in self.order:
                self._pull(name)
        for name in self.order:
            self.slaves[name].exit_initialization_mode()
            if self.slaves[name]._failed:
                raise RuntimeError(self.slaves[name]._failed)

    def run(self):
        self._initialize()
        sl = self.slaves
        t0, h, n, every = self.t0, self.h, self.n, self.every
        vehicles = [(sl[v.plant], sl[v.controller], sl[v.reference], sl[v.disturbance],
                     v.plant, v.controller) for v in self.system.vehicles]

        def vrs(slave, names):
            by = {var.name: vr for vr, var in slave.vars.items()}
            return [by[nm] for nm in names]

        wiring = []
        for p, c, r, d, pn, cn in vehicles:
            links = self.links
            ref_out, ctrl_in_ref = links[(cn, r.instance_name)]
            plant_out, ctrl_in_plant = links[(cn, pn)]
            tau_out, plant_in_tau = links[(pn, cn)]
            dist_out, plant_in_dist = links[(pn, d.instance_name)]
            wiring.append((p, c, r, d, ref_out, ctrl_in_ref + ctrl_in_plant, plant_out, None,
                           tau_out, plant_in_tau + plant_in_dist, dist_out, None,
                           vrs(p, ETA + NU), vrs(c, TAU), pn, cn))
        rec = {"time": []}
        for w in wiring:
            for nm in ETA + NU:
                rec[f"{w[14]}.{nm}"] = []
            for nm in TAU:
                rec[f"{w[15]}.{nm}"] = []

        def record(t):
            rec["time"].append(t)
            for w in wiring:
                for nm, x in zip(ETA + NU, w[0].get_real(w[12])):
                    rec[f"{w[14]}.{nm}"].append(x)
                for nm, x in zip(TAU, w[1].get_real(w[13])):
                    rec[f"{w[15]}.{nm}"].append(x)

        record(t0)
        # outputs read after the last step of each source (the master's buffers)
        bufs = [(r.get_real(ro), p.get_real(po), d.get_real(do))
                for (p, c, r, d, ro, _, po, _, _, _, do, *_) in wiring]
        cpu0 = time.process_time()
        wall0 = time.perf_counter()
        next_rec = every
        for m in range(n):
            t = t0 + m * h
            for k, (p, c, r, d, ro, ci, po, _, to, pi, do, *_) in enumerate(wiring):
                rb, pb, db = bufs[k]
                c.set_real(ci, rb + pb)                  # snapshot at t
                r.do_step(t, h)
                rb = r.get_real(ro)
                d.do_step(t, h)
                db2 = d.get_real(do)
                c.do_step(t, h)
                tb = c.get_real(to)
                p.set_real(pi, tb + db)                  # tau now, dist at t
                p.do_step(t, h)
                pb = p.get_real(po)
                bufs[k] = (rb, pb, db2)
            m1 = m + 1
            if m1 == next_rec or m1 == n:
                record(t0 + m1 * h)
                next_rec += every
        self.wall = time.perf_counter() - wall0
        self.cpu = time.process_time() - cpu0
        for s in sl.values():
            if s._failed:
                raise RuntimeError(s._failed)
        return self.wall, rec
