"""inverse_model (SPEC §12.2): 'full' exact inverse (default) and 'inertia' τ = M_nom ν̇_des."""
import math
import random

import pytest

from fmu_src.pppmath.channel_core import ControllerConfig, ControllerCore
from fmu_src.pppmath.harness import run_auv_loop
from fmu_src.pppmath.vehicle import (INVERSE_MODELS, Vehicle, VehicleParams, jdot_nu, j_apply,
                                     nu_dot_desired)


def _states(n=200, seed=3):
    rnd = random.Random(seed)
    for _ in range(n):
        eta = [rnd.uniform(-50, 50), rnd.uniform(-50, 50), rnd.uniform(-5, 5),
               rnd.uniform(-1.0, 1.0), rnd.uniform(-4, 4)]
        nu = [rnd.uniform(-1, 2), rnd.uniform(-0.5, 0.5), rnd.uniform(-0.5, 0.5),
              rnd.uniform(-0.3, 0.3), rnd.uniform(-0.3, 0.3)]
        U = [rnd.uniform(-2, 2) for _ in range(5)]
        yield eta, nu, U


def test_inertia_inverse_is_M_times_nu_dot_des_exactly():
    veh = Vehicle()
    M = veh.M
    for eta, nu, U in _states():
        nd = nu_dot_desired(eta, nu, U)
        exp = [sum(M[i][j] * nd[j] for j in range(5)) for i in range(5)]
        assert veh.inverse_inertia(eta, nu, U) == exp


def test_inertia_and_full_differ_by_the_forces():
    """full − inertia = −F(ν, θ) (no current): everything but the inertia is left out."""
    veh = Vehicle()
    for eta, nu, U in _states(50):
        full = veh.inverse(eta, nu, U)
        ine = veh.inverse_inertia(eta, nu, U)
        F = veh.forces(nu, eta[3])
        for i in range(5):
            assert full[i] - ine[i] == pytest.approx(-F[i], rel=1e-9, abs=1e-9)


def test_applied_U_inertia_inverts_the_inertia_inverse():
    veh = Vehicle()
    for eta, nu, U in _states(50):
        back = veh.applied_U_inertia(eta, nu, veh.inverse_inertia(eta, nu, U))
        assert back == pytest.approx(U, rel=1e-9, abs=1e-12)


def test_plant_under_inertia_inverse_sees_U_plus_forces():
    """η̈ = U + J M⁻¹ F(ν, θ): the closed loop obeys ż2 = U + U_d with the neglected dynamics in U_d."""
    veh = Vehicle()
    for eta, nu, U in _states(50):
        tau = veh.inverse_inertia(eta, nu, U)
        _, nd = veh.derivatives(eta, nu, tau, [0.0] * 5, 0.0, 0.0)
        acc = [a + b for a, b in zip(j_apply(eta, nd), jdot_nu(eta, nu))]
        F = veh.forces(nu, eta[3])
        MiF = [sum(veh.Minv[i][j] * F[j] for j in range(5)) for i in range(5)]
        Ud = [a + b for a, b in zip(j_apply(eta, MiF), [0.0] * 5)]
        assert acc == pytest.approx([U[i] + Ud[i] for i in range(5)], rel=1e-9, abs=1e-9)


def test_unknown_inverse_model_names_the_parameter():
    assert INVERSE_MODELS == ("full", "inertia")
    with pytest.raises(ValueError, match="inverse_model.*SPEC §12.2"):
        ControllerCore(ControllerConfig(inverse_model="linear"))


def test_inertia_equals_full_on_a_plant_without_forces():
    """No hydrodynamic coefficients, W = B, z_G = 0 and ν = 0: F(ν, θ) = 0 and both inverses agree
    (the rigid-body Coriolis terms vanish only at ν = 0)."""
    zero = {n: 0.0 for n in VehicleParams.names() if n[:2] in ("X_", "Y_", "Z_", "M_", "N_")
            and "dot" not in n}
    p = VehicleParams(**zero, B=299.0, z_G=0.0)
    veh = Vehicle(p)
    for eta, _, U in _states(20):
        nu = [0.0] * 5
        assert veh.inverse(eta, nu, U) == pytest.approx(veh.inverse_inertia(eta, nu, U),
                                                         rel=1e-15, abs=1e-15)


def test_inertia_closed_loop_converges_on_the_remus_plant():
    """Closed loop on the full REMUS 100 plant with the inertia-only inverse: the observer takes the
    neglected Coriolis, damping, lift and restoring forces as U_d."""
    cfg = ControllerConfig(inverse_model="inertia")
    out = run_auv_loop(h=0.01, T=60.0, cfg=cfg, eta0=(58.0, 1.0, 0.5, 0.0, math.pi / 2 - 0.1),
                       nu0=(0.3, 0.0, 0.0, 0.0, 0.0))
    full = run_auv_loop(h=0.01, T=60.0, cfg=ControllerConfig(),
                        eta0=(58.0, 1.0, 0.5, 0.0, math.pi / 2 - 0.1), nu0=(0.3, 0.0, 0.0, 0.0, 0.0))
    e = abs(out["e"][-500:]).max(axis=0)
    ef = abs(full["e"][-500:]).max(axis=0)
    assert all(math.isfinite(x) for x in out["e"].ravel())
    assert e.max() < 0.05, e
    assert not (out["tau"] == full["tau"]).all()
    print("max|e| over the last 5 s: inertia", e, "full", ef)
