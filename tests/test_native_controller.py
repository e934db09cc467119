"""NativePPController: the controller as a native C FMU (fmu_src/native/controller/) against its
pythonfmu twin PPController.

* modelDescription: every attribute of every variable, ModelStructure and units equal the twin's;
* closed loop with the REMUS 100 plant (pppmath.vehicle RK4, SPEC §6.3 disturbances held) for
  every law x observer x delta, 100 s: the native FMU's outputs equal the twin's (largest
  relative difference printed; <= 1e-9, measured bit-identical);
* FMU state get/set/serialize round trips bit for bit, across instances; many instances;
* bad parameters: fmi2Error at exitInitializationMode with the twin's message (naming the
  parameter and the SPEC rule); no libpython in the shared library.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from native_util import Inst, ldd, shared_library, status, variable_table

from pppauv_cosim.fmu_src.pppmath.disturbance import Disturbance
from pppauv_cosim.fmu_src.pppmath.interface import CHANNELS
from pppauv_cosim.fmu_src.pppmath.reference import HelixPath, formation_reference
from pppauv_cosim.fmu_src.pppmath.vehicle import Vehicle

NAME, TWIN = "NativePPController", "PPController"
STATE = ["x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r"]
REF = ([f"{c}_d" for c in CHANNELS] + [f"{c}_d_dot" for c in CHANNELS]
       + [f"{c}_d_ddot" for c in CHANNELS])
TAU = ["tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N"]
ETA0 = (58.0, 1.0, 0.5, 0.05, math.pi / 2 - 0.1)
NU0 = (0.3, 0.0, 0.0, 0.0, 0.0)
MEASURED = {}


@pytest.fixture(scope="module")
def fmus():
    from pppauv_cosim.fmus.build import ensure_built
    return ensure_built([NAME, TWIN], log=None)


def test_model_description_equals_the_twin(fmus):
    nat, py = variable_table(fmus[NAME]), variable_table(fmus[TWIN])
    assert nat[0] == py[0]
    assert nat[1:4] == py[1:4]
    md = nat[4]
    assert md.coSimulation.modelIdentifier == NAME and not md.coSimulation.needsExecutionTool
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate


def _loop(fmus, params, T=100.0, h=0.01):
    """The twin and the native FMU, each in its own closed loop with the plant."""
    insts = {k: Inst(fmus[k], k, logging=True) for k in (TWIN, NAME)}
    for f in insts.values():
        f.fmu.setupExperiment(startTime=0.0)
        f.fmu.enterInitializationMode()
        f.set(params)
    st0 = [status(f.fmu.exitInitializationMode) for f in insts.values()]
    veh, path, dist = Vehicle(), HelixPath(), Disturbance("paper63")
    vr_r = {k: f.vrs(*[v.name for v in f.md.modelVariables
                       if v.causality == "output" and v.type == "Real"]) for k, f in insts.items()}
    vr_i = {k: f.vrs(*[v.name for v in f.md.modelVariables
                       if v.causality == "output" and v.type == "Integer"])
            for k, f in insts.items()}
    vr_in = {k: f.vrs(*(STATE + REF)) for k, f in insts.items()}
    vr_tau = {k: f.vrs(*TAU) for k, f in insts.items()}
    rec = {k: [] for k in insts}
    state = {k: ([*ETA0], [*NU0]) for k in insts}
    steps = 0
    stops = {}
    for k in range(int(round(T / h))):
        t = k * h
        z1d, z2d, zdd = formation_reference(t, path, 0.0, 0.0)
        for key, f in insts.items():
            if key in stops:
                continue
            eta, nu = state[key]
            f.fmu.setReal(vr_in[key], [*eta, *nu, *z1d, *z2d, *zdd])
            rc = status(f.fmu.doStep, t, h)
            if rc:
                stops[key] = (k, rc)
                continue
            rec[key].append(f.fmu.getReal(vr_r[key]) + f.fmu.getInteger(vr_i[key]))
            tau = f.fmu.getReal(vr_tau[key])
            state[key] = veh.rk4_step(eta, nu, tau, dist.value(t), 0.0, 0.0, h)
        if stops:
            break
        steps = k + 1
    return insts, rec, steps, stops, st0


def _errors(f):
    return [m.split("] ", 1)[1] if m.startswith("[") else m for m in f.errors()]


LAWS = [("pp_iftsmc", "exact"), ("pp_iftsmc", "paper62"), ("aftsmc", "exact"),
        ("ftsmc", "exact"), ("ntsmc", "exact")]
OBSERVERS = ["ftsmdo_implicit", "ftsmdo_explicit", "smdo", "eso", "none"]


@pytest.mark.parametrize("delta", [0.0, 1.0])
@pytest.mark.parametrize("observer", OBSERVERS)
@pytest.mark.parametrize("law,variant", LAWS)
def test_closed_loop_equals_the_twin(fmus, law, variant, observer, delta, capsys):
    params = dict(law=law, pp_variant=variant, observer=observer, delta=delta,
                  floor_policy="warn")
    insts, rec, n, stops, st0 = _loop(fmus, params)
    assert st0 == [0, 0]
    a, b = np.array(rec[TWIN][:n], float), np.array(rec[NAME][:n], float)
    same = np.array_equal(a, b)
    scale = np.maximum(np.max(np.abs(a), axis=0), 1e-300) if n else 1.0
    rel = float(np.max(np.abs(a - b) / scale)) if n else 0.0
    MEASURED[(law, variant, observer, delta)] = rel
    with capsys.disabled():
        print(f"\n[native controller {law}/{variant} {observer} delta={delta:g}] {n} steps, "
              f"largest relative difference {rel:.3g} ({'bit-identical' if same else 'differs'})"
              + (f"; both stop: {_errors(insts[NAME])[-1]}" if stops else ""))
    if stops:     # the same model error at the same step, fmi2Error (the twin: fmi2Discard)
        assert set(stops) == {TWIN, NAME} and stops[TWIN][0] == stops[NAME][0]
        assert stops[NAME][1] == 3
        assert _errors(insts[NAME])[-1] == _errors(insts[TWIN])[-1]
    assert rel <= 1e-9
    for f in insts.values():
        f.free()


def test_state_round_trip_is_bit_identical(fmus):
    p = Inst(fmus[NAME], "p").start({"observer": "eso", "delta": 0.0, "floor_policy": "warn"})
    vals = dict(zip(STATE, [52, 10, 3, 0.0, 0.5, 0, 0, 0, 0, 0]))
    vals.update({"x_d": 60, "psi_d": 1.5707963, "y_d_dot": 0.37})
    p.set(vals)

    def drive(f, t0, n):
        out = []
        for k in range(n):
            f.set({"u": 0.01 * k, "r": -0.001 * k})
            f.fmu.doStep(t0 + k * 0.01, 0.01)
            out.append(f.get(*f.outputs) + f.get("violations", "rearms", "margin_exits_x"))
        return out

    drive(p, 0.0, 30)
    s = p.fmu.getFMUstate()
    ref = drive(p, 0.3, 40)
    p.fmu.setFMUstate(s)
    assert drive(p, 0.3, 40) == ref
    blob = p.fmu.serializeFMUstate(s)
    q = Inst(fmus[NAME], "q")              # fresh, never initialized, other parameters
    qs = q.fmu.deSerializeFMUstate(blob)
    q.fmu.setFMUstate(qs)
    q.set(vals)
    assert drive(q, 0.3, 40) == ref
    assert status(q.fmu.deSerializeFMUstate, blob[:-1]) == 3
    p.fmu.freeFMUstate(s)
    q.fmu.freeFMUstate(qs)
    p.free()
    q.free()


def test_many_instances_at_once(fmus):
    laws = [LAWS[k % len(LAWS)] for k in range(20)]
    insts = [Inst(fmus[NAME], f"i{k}").start({"law": l, "pp_variant": v, "floor_policy": "warn"})
             for k, (l, v) in enumerate(laws)]
    solo = {}
    for lv in set(laws):
        f = Inst(fmus[NAME], "solo").start({"law": lv[0], "pp_variant": lv[1],
                                            "floor_policy": "warn"})
        f.set({"x": 0.3, "u": 0.1})
        solo[lv] = f.drive(0.0, 20)
        f.free()
    rows = {k: [] for k in range(len(insts))}
    for f in insts:
        f.set({"x": 0.3, "u": 0.1})
    for n in range(20):
        for k, f in enumerate(insts):
            rows[k] += f.drive(n * 0.01, 1)
    for k, f in enumerate(insts):
        assert rows[k] == solo[laws[k]]
        f.free()


@pytest.mark.parametrize("params,word", [
    ({"pp_q": 4}, "q = 4 violates 'q is an odd positive integer' (SPEC §6.1, §9 P8)"),
    ({"kappa3": 0.4}, "kappa3 = 0.4 violates 'kappa3 > 1/2'"),
    ({"delta": 1.5}, "delta = 1.5 violates '0 <= delta <= 1' (SPEC §4, §9 P8)"),
    ({"rho_inf_y": 0.0}, "rho_inf[1] = 0.0 violates 'rho_inf > 0'"),
    ({"law": "pid"}, "law = 'pid' is not one of"),
    ({"observer": "kalman"}, "observer = 'kalman' is not one of"),
    ({"inverse_model": "linear"}, "inverse_model = 'linear' is not one of ('full', 'inertia') "
                                  "(SPEC §12.2)"),
    ({"nom_Iy": -4.0}, "Iy = -4.0, Iz = 3.45 kg.m2 must be > 0"),
    ({"theta_max": math.nan}, "parameter theta_max = nan is not finite"),
])
def test_bad_parameters_are_errors_with_the_twins_message(fmus, params, word):
    msgs = {}
    for key in (TWIN, NAME):
        f = Inst(fmus[key], "bad", logging=True)
        f.fmu.setupExperiment(startTime=0.0)
        f.fmu.enterInitializationMode()
        f.set(params)
        rc = status(f.fmu.exitInitializationMode)
        assert rc == (3 if key == NAME else 0)      # pythonfmu cannot return fmi2Error here
        assert status(f.fmu.doStep, 0.0, 0.01) != 0
        msgs[key] = _errors(f)[0]
        f.free()
    assert word in msgs[NAME] and msgs[NAME].startswith("initialization failed: ")
    if "nom_Iy" not in params:          # the twin also lists numpy's eigenvalues there
        assert msgs[NAME] == msgs[TWIN]


def test_floor_refusal_at_first_step_with_floor_policy_error(fmus):
    f = Inst(fmus[NAME], "floor").start({"rho_inf_x": 5e-5, "floor_policy": "error"})
    assert status(f.fmu.doStep, 0.0, 0.01) == 3
    assert "rho_inf[0] (x) = 5e-05 violates" in f.errors()[-1] and "P2" in f.errors()[-1]
    f.free()


def test_no_python_in_the_shared_library(fmus, tmp_path):
    text = ldd(shared_library(fmus[NAME], tmp_path)).lower()
    assert "libm" in text and "python" not in text and "numpy" not in text
