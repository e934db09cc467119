"""PPController FMU through fmpy: SPEC §11 oracles, parameter validation (SPEC §9 P8)."""
import pytest

from fmi_util import Loaded

S = ["x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r"]
REF = ["x_d", "y_d", "z_d", "theta_d", "psi_d", "x_d_dot", "y_d_dot", "z_d_dot", "theta_d_dot",
       "psi_d_dot", "x_d_ddot", "y_d_ddot", "z_d_ddot", "theta_d_ddot", "psi_d_ddot"]

PAPER_RHO = dict(rho0=0.15, rho_inf_x=5e-5, rho_inf_y=5e-5, rho_inf_z=5e-5, rho_inf_theta=5e-5,
                 rho_inf_psi=5e-5, sigma=0.1, t_f=80.0, auto_rho0=False, rearm=False,
                 floor_policy="off", observer="none")


@pytest.mark.parametrize("variant,delta,U_exp,s_exp", [
    ("exact", 0.0, -9.875603444921e-2, 2.894978982996e-2),
    ("exact", 1.0, -0.1105177680268, 0.3225910037418),
    ("paper62", 0.0, -9.882156961346e-2, None),
    ("paper62", 1.0, -0.1105386006819, None),
])
def test_pp_iftsmc_output_oracle(fmus, variant, delta, U_exp, s_exp):
    """SPEC §11 'PP-IFTSMC output' at t = 10 s, e = .03, ė = −.004, z̈1d = .001, Ûd = .1.

    U depends on z̈1d − Ûd only, so with observer 'none' (Ûd = 0) z̈1d = .001 − .1 is fed.
    The envelope is armed at t = 0 (first step, e = .03 inside ρ0) and the law evaluated at 10 s.
    """
    c = Loaded(fmus["PPController"]).init(pp_variant=variant, delta=delta, **PAPER_RHO)
    c.set(dict(zip(S, [0.03, 0, 0, 0, 0, -0.004, 0, 0, 0, 0])))
    c.set({"x_d_ddot": 0.001 - 0.1})
    c.fmu.doStep(0.0, 0.01)
    c.fmu.doStep(10.0, 0.01)
    U, s, rho = c.get("U_x", "s_x", "rho_x")
    c.free()
    assert rho == pytest.approx(5.444624058053e-2, rel=1e-9)
    assert U == pytest.approx(U_exp, rel=1e-9)
    if s_exp is not None:
        assert s == pytest.approx(s_exp, rel=1e-9)


@pytest.mark.parametrize("observer,gamma,z_prev,z2,Ud_exp", [
    ("ftsmdo_implicit", 0.2, 0.0, 0.05, 0.8389938336391),
    ("ftsmdo_implicit", 3.2, 0.0, 0.05, 3.441941609272),
    ("ftsmdo_explicit", 0.2, 0.05, 0.1, 0.9665722700867),
])
def test_observer_single_step_oracle(fmus, observer, gamma, z_prev, z2, Ud_exp):
    """SPEC §11 observer single steps (h = .01). Step 1 initialises ẑ2 = z2 with U = 0 (zero
    error); step 2 measures the new z2 = ẋ = u (θ = ψ = 0)."""
    c = Loaded(fmus["PPController"]).init(observer=observer, gamma_o=gamma)
    c.set({"u": z_prev, "x_d_dot": z_prev})
    c.fmu.doStep(0.0, 0.01)
    assert c.get("U_x")[0] == 0.0 and c.get("Ud_hat_x")[0] == 0.0
    c.set({"u": z2})
    c.fmu.doStep(0.01, 0.01)
    Ud, = c.get("Ud_hat_x")
    c.free()
    assert Ud == pytest.approx(Ud_exp, rel=1e-9)


@pytest.mark.parametrize("params,word", [
    ({"pp_q": 4}, "q"),
    ({"pp_p": 3, "pp_q": 5}, "q"),
    ({"obs_m": 2}, "m"),
    ({"kappa3": 0.4}, "kappa3"),
    ({"delta": 1.5}, "delta"),
    ({"rho0": 0.001}, "rho"),
    ({"t_f": 0.0}, "t_f"),
    ({"law": "pid"}, "law"),
    ({"observer": "kalman"}, "observer"),
    ({"inverse_model": "linear"}, "inverse_model"),
])
def test_parameter_validation_names_the_parameter(fmus, params, word, capfd):
    from fmpy.fmi1 import FMICallException
    messages = []
    c = Loaded(fmus["PPController"], logging=True)
    c.set(params)
    c.fmu.exitInitializationMode()     # logs the error (pythonfmu cannot return fmi2Error here)
    with pytest.raises(FMICallException):
        c.fmu.doStep(0.0, 0.01)        # ... and every step is refused
    c.fmu.freeInstance()               # a free after the error must not crash
    out = capfd.readouterr()
    text = out.out + out.err
    assert word in text and ("SPEC" in text or "not one of" in text), text


def test_rho_inf_below_floor_is_refused_at_first_step(fmus, capfd):
    """SPEC §9 P2: ρ∞ = 5e-5 with the implicit FT-SMDO at h = .01 is infeasible (floor .0224);
    with floor_policy = "error" the controller refuses the step (SPEC §13.2)."""
    from fmpy.fmi1 import FMICallException
    c = Loaded(fmus["PPController"], logging=True).init(rho_inf_x=5e-5, floor_policy="error")
    with pytest.raises(FMICallException):
        c.fmu.doStep(0.0, 0.01)
    c.fmu.freeInstance()
    text = capfd.readouterr().out
    assert "rho_inf" in text and "P2" in text


def test_get_set_state_restores_controller(fmus):
    c = Loaded(fmus["PPController"]).init()
    vals = dict(zip(S, [52, 10, 3, 0.0, 0.5, 0, 0, 0, 0, 0]))
    vals.update({"x_d": 60, "psi_d": 1.5707963, "y_d_dot": 0.37})
    c.set(vals)
    outs = ["tau_X", "tau_Y", "tau_N", "U_x", "Ud_hat_x", "rho_x", "eps_psi", "s_y"]

    def run(n, t0):
        res = []
        for k in range(n):
            c.set({"u": 0.01 * k, "r": -0.001 * k})
            c.fmu.doStep(t0 + k * 0.01, 0.01)
            res.append(c.get(*outs))
        return res

    run(30, 0.0)
    st = c.fmu.getFMUstate()
    a = run(20, 0.3)
    c.fmu.setFMUstate(st)
    b = run(20, 0.3)
    c.fmu.setFMUstate(c.fmu.deSerializeFMUstate(c.fmu.serializeFMUstate(st)))
    d = run(20, 0.3)
    c.free()
    assert a == b == d


@pytest.mark.parametrize("model", ["full", "inertia"])
def test_inverse_model_parameter(fmus, model):
    """SPEC §12.2: with 'inertia' τ = M_nom J⁻¹(U − J̇ν) exactly; 'full' is the exact inverse."""
    from pppauv_cosim.fmu_src.pppmath.vehicle import Vehicle
    c = Loaded(fmus["PPController"]).init(inverse_model=model)
    eta, nu = [52.0, 10.0, 3.0, 0.1, 0.5], [0.3, 0.05, -0.02, 0.01, 0.02]
    c.set(dict(zip(S, eta + nu)))
    c.set({"x_d": 60.0, "psi_d": 1.5707963, "y_d_dot": 0.37})
    c.fmu.doStep(0.0, 0.01)
    tau = list(c.get("tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N"))
    U = list(c.get("U_x", "U_y", "U_z", "U_theta", "U_psi"))
    c.free()
    veh = Vehicle()
    exp = veh.inverse_inertia(eta, nu, U) if model == "inertia" else veh.inverse(eta, nu, U)
    assert tau == exp


def test_envelope_counts_per_channel(fmus):
    """SPEC §12.3 outputs: a margin exit in x (w = 0.97), a strict violation in θ (w = 1.5);
    both re-arm; totals: violations = strict only."""
    from pppauv_cosim.fmu_src.pppmath.performance import ImprovedPerformance
    c = Loaded(fmus["PPController"]).init()
    c.set(dict(zip(S, [0.03, 0, 0, 0, 0, 0, 0, 0, 0, 0])))
    c.fmu.doStep(0.0, 0.01)                           # arms every channel, rho0 = 0.15
    rho = ImprovedPerformance(0.15, 0.0224, 0.1, 80.0).eval
    c.set({"x": 0.97 * rho(0.01)[0]})
    c.fmu.doStep(0.01, 0.01)
    c.set({"x": 0.0, "theta": 1.5 * rho(0.02)[0]})
    c.fmu.doStep(0.02, 0.01)
    names = [f"{k}_{ch}" for k in ("violations", "margin_exits", "rearms")
             for ch in ("x", "y", "z", "theta", "psi")]
    got = dict(zip(names, c.get(*names)))
    tot = c.get("violations", "margin_exits", "rearms")
    c.free()
    assert [got[f"violations_{ch}"] for ch in "x y z theta psi".split()] == [0, 0, 0, 1, 0]
    assert [got[f"margin_exits_{ch}"] for ch in "x y z theta psi".split()] == [1, 0, 0, 0, 0]
    assert [got[f"rearms_{ch}"] for ch in "x y z theta psi".split()] == [1, 0, 0, 1, 0]
    assert tot == [1, 1, 2]
