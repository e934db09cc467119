"""Vehicle math: kinematics, J̇ν and the feedback-linearization inverse (SPEC §1, §11)."""
import math
import random

import pytest

from pppauv_cosim.fmu_src.pppmath import vehicle as V

ETA = [0.0, 0.0, 0.0, 0.3, 0.5]
NU = [0.3, 0.05, -0.02, 0.01, 0.02]
U = [0.1, -0.2, 0.05, 0.01, -0.02]


def test_jdot_nu_oracle():
    exp = [-4.681550173410e-3, 4.138426336712e-3, -2.806905426045e-3, 0.0, 6.475964293853e-5]
    got = V.jdot_nu(ETA, NU)
    for g, e in zip(got, exp):
        assert g == pytest.approx(e, rel=1e-9, abs=1e-15)


def test_nu_dot_desired_oracle():
    exp = [-0.021339888143, -0.229335331739, 0.048674511862, 0.01, -0.019168597032]
    got = V.nu_dot_desired(ETA, NU, U)
    for g, e in zip(got, exp):
        assert g == pytest.approx(e, rel=1e-9)


def test_jdot_matches_finite_difference():
    """J̇ν from SPEC §1 equals d/dt (J(η)ν) at fixed ν along η̇ = Jν."""
    h = 1e-6
    ed = V.j_apply(ETA, NU)
    ep = [ETA[i] + h * ed[i] for i in range(5)]
    em = [ETA[i] - h * ed[i] for i in range(5)]
    fd = [(a - b) / (2 * h) for a, b in zip(V.j_apply(ep, NU), V.j_apply(em, NU))]
    for g, e in zip(V.jdot_nu(ETA, NU), fd):
        assert g == pytest.approx(e, rel=1e-6, abs=1e-10)


@pytest.mark.parametrize("current", [(0.0, 0.0), (0.5, math.radians(30))])
def test_inverse_gives_eta_ddot_equal_U(current):
    """With nominal = true model, τ = inverse(η, ν, U) makes η̈ = U to round-off (SPEC §1)."""
    veh = V.Vehicle()
    rng = random.Random(1)
    for _ in range(200):
        eta = [rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-5, 5),
               rng.uniform(-1.0, 1.0), rng.uniform(-6, 6)]
        nu = [rng.uniform(-1, 2), rng.uniform(-.5, .5), rng.uniform(-.5, .5),
              rng.uniform(-.3, .3), rng.uniform(-.3, .3)]
        u = [rng.uniform(-3, 3) for _ in range(5)]
        tau = veh.inverse(eta, nu, u, *current)
        got = veh.applied_U(eta, nu, tau, *current)
        for g, e in zip(got, u):
            assert g == pytest.approx(e, abs=1e-12)


def test_current_unknown_to_inverse_shows_up_as_disturbance():
    veh = V.Vehicle()
    tau = veh.inverse(ETA, NU, U, 0.0, 0.0)
    got = veh.applied_U(ETA, NU, tau, 0.5, 0.5)
    assert max(abs(g - u) for g, u in zip(got, U)) > 1e-3


def test_mass_matrix_is_symmetric_positive_definite():
    import numpy as np
    M = np.array(V.mass_matrix(V.VehicleParams()))
    assert np.allclose(M, M.T)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    assert V.VehicleParams().problems() == []
    assert V.VehicleParams(W=-1).problems()


def test_rk4_converges_fourth_order():
    veh = V.Vehicle()
    tau = [20.0, 5.0, -3.0, 0.5, 0.2]
    zero = [0.0] * 5

    def run(h, T=2.0):
        eta, nu = [0, 0, 0, 0.1, 0.2], [0.5, 0, 0, 0, 0]
        for _ in range(round(T / h)):
            eta, nu = veh.rk4_step(eta, nu, tau, zero, 0.3, 0.4, h)
        return eta[0]

    e1 = abs(run(0.1) - run(0.0125))
    e2 = abs(run(0.05) - run(0.0125))
    assert e1 / e2 > 10  # ~16 for 4th order


@pytest.mark.parametrize("current", [0.0, 0.5])
def test_held_input_rate_is_the_slope_of_applied_U_under_a_held_tau(current):
    """The τ-hold term (floor_model): integrate the plant with τ held over h and compare the change of
    applied_U(x(t), τ) with h·Ṁ (first order in h: the quotient converges as h -> 0)."""
    veh = V.Vehicle()
    tau, dist = [40.0, 8.0, -5.0, 1.5, -2.0], [0.2, -0.1, 0.05, 0.01, 0.02]
    eta, nu = [1.0, 2.0, 3.0, 0.2, 0.7], [1.2, 0.1, -0.05, 0.02, 0.05]
    mdot = veh.held_input_rate(eta, nu, tau, dist, current, 0.5)
    a0 = veh.applied_U(eta, nu, tau, current, 0.5)
    errs = []
    for h in (0.002, 0.001):
        e1, n1 = veh.rk4_step(eta, nu, tau, dist, current, 0.5, h)
        a1 = veh.applied_U(e1, n1, tau, current, 0.5)
        slope = [(a1[i] - a0[i]) / h for i in range(5)]
        errs.append(max(abs(slope[i] - mdot[i]) for i in range(5)))
        assert errs[-1] < 0.05 * max(abs(m) for m in mdot)
    assert errs[1] < 0.6 * errs[0]          # O(h): halves with h
    assert max(abs(m) for m in mdot) > 1e-3  # not trivially zero
