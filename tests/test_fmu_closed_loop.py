"""Single-AUV closed loop on the FMUs with a plain fmpy Gauss–Seidel loop (issue 2, SPEC §11 [D]).

reference → controller → plant, disturbance → plant. Non-feedthrough outputs (plant state,
reference, disturbance) are read at t; the controller's τ is read right after its step
(docs/ARCHITECTURE.md 'Timing of the master').
"""
import numpy as np
import pytest

from fmi_util import Loaded

S = ["x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r"]
R = ["x_d", "y_d", "z_d", "theta_d", "psi_d", "x_d_dot", "y_d_dot", "z_d_dot", "theta_d_dot",
     "psi_d_dot", "x_d_ddot", "y_d_ddot", "z_d_ddot", "theta_d_ddot", "psi_d_ddot"]
TAU = ["tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N"]
D = ["dist_x", "dist_y", "dist_z", "dist_theta", "dist_psi"]
CH = ["x", "y", "z", "theta", "psi"]


def vrs(inst, names):
    return [inst.vars[n].valueReference for n in names]


def loop(fmus, T, h=0.01, dist_profile="paper63", plant_params=None, ctrl_params=None,
         probe=None):
    ref = Loaded(fmus["FormationReference"], "ref").init(side=0)
    dist = Loaded(fmus["OceanDisturbance"], "dist").init(profile=dist_profile)
    ctrl = Loaded(fmus["PPController"], "ctrl").init(**(ctrl_params or {}))
    plant = Loaded(fmus["AuvPlant"], "plant").init(
        **(plant_params or dict(x0=52, y0=10, z0=3, theta0=0, psi0=0.5)))
    pS, cS, rR, cR = vrs(plant, S), vrs(ctrl, S), vrs(ref, R), vrs(ctrl, R)
    cT, pT, dD, pD = vrs(ctrl, TAU), vrs(plant, TAU), vrs(dist, D), vrs(plant, D)
    cE = vrs(ctrl, [f"e_{c}" for c in CH] + [f"U_{c}" for c in CH])
    N = round(T / h)
    rec = np.zeros((N, 10))
    for k in range(N):
        t = k * h
        ctrl.fmu.setReal(cS, plant.fmu.getReal(pS))
        ctrl.fmu.setReal(cR, ref.fmu.getReal(rR))
        plant.fmu.setReal(pD, dist.fmu.getReal(dD))
        ctrl.fmu.doStep(t, h)
        plant.fmu.setReal(pT, ctrl.fmu.getReal(cT))
        if probe is not None:
            probe(k, t, plant, ctrl)
        plant.fmu.doStep(t, h)
        ref.fmu.doStep(t, h)
        dist.fmu.doStep(t, h)
        rec[k] = ctrl.fmu.getReal(cE)
    counters = ctrl.get("violations", "rearms")
    for inst in (ref, dist, ctrl, plant):
        inst.free()
    return np.arange(N) * h, rec, counters


def settling(t, e, tol=0.01):
    bad = np.nonzero(np.abs(e) >= tol)[0]
    return t[0] if bad.size == 0 else t[bad[-1]] + (t[1] - t[0])


@pytest.mark.slow
def test_single_auv_reaches_spec_D_settling_times(fmus):
    """SPEC §11 [D]: t(|e| < 0.01) = [9.68 10.20 8.89 4.76 7.63] s on the double integrator.
    The FMU loop has the real REMUS plant behind the exact inverse, ZOH τ and ZOH Ud: within 10 %."""
    t, rec, (viol, rearms) = loop(fmus, T=250.0)
    ts = [settling(t, rec[:, i]) for i in range(5)]
    for got, exp in zip(ts, [9.68, 10.20, 8.89, 4.76, 7.63]):
        assert got == pytest.approx(exp, rel=0.10)
    late = t >= 200
    maxe = np.abs(rec[late, :5]).max(axis=0)
    assert np.all(maxe <= np.array([.0069, .0022, .0015, .0013, .0014]) * 1.10)
    assert viol == 0 and rearms == 0


def test_linearization_eta_ddot_equals_U_on_the_fmus(fmus):
    """Nominal plant, no disturbance, no current: η̈ at each step start equals the controller's U.

    η̈ is measured on the plant FMU by probe steps of δ, 2δ, 4δ from a saved FMU state,
    Richardson-extrapolated to O(δ³), then the state is restored and the loop goes on."""
    delta = 2e-5
    errs = []

    def probe(k, t, plant, ctrl):
        if k % 25:
            return
        U = ctrl.get(*[f"U_{c}" for c in CH])
        st = plant.fmu.getFMUstate()
        v0 = np.array(plant.get(*[f"{c}_dot" for c in CH]))
        D = []
        for m in (1, 2, 4):
            plant.fmu.setFMUstate(st)
            plant.fmu.doStep(t, m * delta)
            D.append((np.array(plant.get(*[f"{c}_dot" for c in CH])) - v0) / (m * delta))
        plant.fmu.setFMUstate(st)
        plant.fmu.freeFMUstate(st)
        acc = (8 * D[0] - 6 * D[1] + D[2]) / 3
        errs.append(np.abs(acc - np.array(U)).max() / max(1.0, np.abs(U).max()))

    loop(fmus, T=5.0, dist_profile="none", probe=probe)
    assert len(errs) == 20
    print("max relative |eta_ddot - U|:", max(errs))
    assert max(errs) < 1e-8
