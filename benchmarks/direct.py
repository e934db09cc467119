"""The in-process floor: the closed loop of a formation scenario as direct calls of the fmu_src
math (``pppmath``), without FMI.

Same step, same algorithm and the same arithmetic as the four pythonfmu FMUs (AuvPlant,
PPController, FormationReference, OceanDisturbance) driven by the master:

* Gauss–Seidel: reference and disturbance outputs are the values published after their previous
  ``doStep(t - h, h)`` (i.e. evaluated at ``(t - h) + h``, exactly as the FMUs do), the controller
  samples the plant state at ``t`` and its τ reaches the plant in the same macro step;
* Jacobi: the plant gets the τ of the previous macro step (0 at the first step).

Every vehicle is independent (the references are functions of time), so the loop runs vehicle by
vehicle inside each macro step, as the master does. Parameter values come from the checked
:class:`pppauv_cosim.setup.system.System` (scenario settings, else the modelDescription start values),
so the run reproduces the co-simulation bit for bit (the benchmark checks it).
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FMU_SRC = ROOT / "fmu_src"
if str(FMU_SRC) not in sys.path:
    sys.path.insert(0, str(FMU_SRC))

from pppmath.channel_core import ControllerCore, config_from_fmu, tracking_errors  # noqa: E402
from pppmath.disturbance import Disturbance  # noqa: E402
from pppmath.reference import HelixPath, formation_reference, slot_offset  # noqa: E402
from pppmath.vehicle import REMUS100, Vehicle, VehicleParams, j_apply  # noqa: E402

ETA = ("x", "y", "z", "theta", "psi")
NU = ("u", "v", "w", "q", "r")
TAU = ("tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N")
#: what the direct loop records per vehicle (compared against the co-simulation)
RECORDED = {"plant": ETA + NU, "controller": TAU}


class _Vehicle:
    """The math objects of one vehicle, set up as the four FMUs set themselves up."""

    def __init__(self, system, spec):
        P = system.instances[spec.plant]
        C = system.instances[spec.controller]
        R = system.instances[spec.reference]
        D = system.instances[spec.disturbance]
        self.names = (spec.plant, spec.controller)
        # plant (AuvPlant._initialize)
        self.veh = Vehicle(VehicleParams(**{n: P.value(n) for n in REMUS100}))
        self.eta = [float(P.value(f"{n}0")) for n in ETA]
        self.nu = [float(P.value(f"{n}0")) for n in NU]
        self.tau_max = [P.value(f"{n}_max") for n in TAU]
        self.max_internal_step = P.value("max_internal_step")
        self.theta_max = P.value("theta_max")
        self.cs = P.value("current_speed")
        self.cd = P.value("current_direction")
        # controller (PPController._initialize)
        self.core = ControllerCore(config_from_fmu(lambda n: C.value(n)))
        self.nom = Vehicle(VehicleParams(**{n: C.value(f"nom_{n}") for n in REMUS100}))
        self.ctau_max = [C.value(f"{n}_max") for n in TAU]
        self.ctheta_max = C.value("theta_max")
        known = C.value("current_known")
        self.ncs, self.ncd = ((C.value("nom_current_speed"), C.value("nom_current_direction"))
                              if known else (0.0, 0.0))
        self.tau = [0.0] * 5   # the controller's tau outputs before its first step
        # reference (FormationReference._initialize)
        self.path = HelixPath(R0=R.value("R0"), period=R.value("period"), climb=R.value("climb"),
                              x_c=R.value("x_c"), y_c=R.value("y_c"), z_0=R.value("z_0"))
        side = R.value("side")
        self.ab = slot_offset(R.value("R_f"), R.value("beta_f"), side) if side else (0.0, 0.0)
        # disturbance (OceanDisturbance._initialize)
        self.dist = Disturbance(D.value("profile"),
                                amplitudes=[D.value(f"u{i}") for i in range(1, 6)],
                                scale=D.value("scale"), time_offset=D.value("time_offset"))
        self.validated = None


def _controller_step(v, t, h, zref):
    """PPController._step without the FMI layer."""
    core = v.core
    if v.validated != h:
        problems = core.validate(h)
        if problems:
            raise RuntimeError("; ".join(problems))
        v.validated = h
    eta, nu = v.eta, v.nu
    if not abs(eta[3]) < v.ctheta_max:
        raise RuntimeError(f"|theta| >= theta_max at t = {t}")
    z1d, z2d, zdd = zref
    if not abs(z1d[3]) < v.ctheta_max:
        raise RuntimeError(f"|theta_d| >= theta_max at t = {t}")
    z2 = j_apply(eta, nu)
    e, e_dot = tracking_errors(eta, z2, z1d, z2d)
    res = core.step(t, e, e_dot, zdd, z2)
    U = res.U
    inertia = core.cfg.inverse_model == "inertia"
    tau = (v.nom.inverse_inertia(eta, nu, U) if inertia
           else v.nom.inverse(eta, nu, U, v.ncs, v.ncd))
    sat = False
    lims = v.ctau_max
    for i in range(5):
        lim = lims[i]
        if tau[i] > lim:
            tau[i], sat = lim, True
        elif tau[i] < -lim:
            tau[i], sat = -lim, True
    if not sat:
        U_applied = U
    elif inertia:
        U_applied = v.nom.applied_U_inertia(eta, nu, tau)
    else:
        U_applied = v.nom.applied_U(eta, nu, tau, v.ncs, v.ncd)
    core.advance(U_applied, h)
    return tau


def _plant_step(v, t, h, tau_in, dist):
    """AuvPlant._step without the FMI layer."""
    tau = []
    for i in range(5):
        lim = v.tau_max[i]
        val = tau_in[i]
        tau.append(lim if val > lim else (-lim if val < -lim else val))
    nsub = max(1, math.ceil(h / v.max_internal_step - 1e-9))
    hs = h / nsub
    eta, nu = v.eta, v.nu
    step = v.veh.rk4_step
    for _ in range(nsub):
        eta, nu = step(eta, nu, tau, dist, v.cs, v.cd, hs)
        if not abs(eta[3]) < v.theta_max:
            raise RuntimeError(f"|theta| >= theta_max in [{t}, {t + h}]")
    for x in eta + nu:
        if not math.isfinite(x):
            raise RuntimeError(f"state became non-finite during [{t}, {t + h}] s")
    v.eta, v.nu = eta, nu


class DirectLoop:
    """``DirectLoop(system, algorithm=None).run() -> (wall_seconds, samples)``.

    ``samples``: {'time': list, 'inst.var': list} at the scenario's output interval, for the plant
    states and the controller τ of every vehicle (the signals the benchmark compares).
    """

    def __init__(self, system, algorithm: str | None = None):
        self.system = system
        sim = system.simulation
        self.algorithm = algorithm or sim.algorithm
        self.t0, self.h, self.n = sim.start, sim.step, sim.n_steps
        self.every = sim.record_every
        self.vehicles = [_Vehicle(system, spec) for spec in system.vehicles]

    def _record(self, rec, t):
        rec["time"].append(t)
        for v in self.vehicles:
            p, c = v.names
            for n, x in zip(ETA + NU, v.eta + v.nu):
                rec[f"{p}.{n}"].append(x)
            for n, x in zip(TAU, v.tau):
                rec[f"{c}.{n}"].append(x)

    def run(self):
        t0, h, n, every = self.t0, self.h, self.n, self.every
        vehicles = self.vehicles
        rec = {"time": []}
        for v in vehicles:
            p, c = v.names
            for nm in ETA + NU:
                rec[f"{p}.{nm}"] = []
            for nm in TAU:
                rec[f"{c}.{nm}"] = []
        # outputs published at initialization (t0)
        refs = [formation_reference(t0, v.path, *v.ab) for v in vehicles]
        dists = [v.dist.value(t0) for v in vehicles]
        self._record(rec, t0)
        jacobi = self.algorithm == "jacobi"
        cpu0 = time.process_time()
        wall0 = time.perf_counter()
        next_rec = every
        for m in range(n):
            t = t0 + m * h
            for k, v in enumerate(vehicles):
                if jacobi:
                    tau_prev = v.tau
                    v.tau = _controller_step(v, t, h, refs[k])
                    _plant_step(v, t, h, tau_prev, dists[k])
                else:
                    v.tau = _controller_step(v, t, h, refs[k])
                    _plant_step(v, t, h, v.tau, dists[k])
                refs[k] = formation_reference(t + h, v.path, *v.ab)
                dists[k] = v.dist.value(t + h)
            m1 = m + 1
            if m1 == next_rec or m1 == n:
                self._record(rec, t0 + m1 * h)
                next_rec += every
        wall = time.perf_counter() - wall0
        self.cpu = time.process_time() - cpu0
        self.wall = wall
        return wall, rec
