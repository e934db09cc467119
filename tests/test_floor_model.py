"""The floor model of SPEC §12.1 (issue 12 item 1): the residual the co-simulation produces per
observer and input treatment, and the setup check built on it."""
from __future__ import annotations

from pathlib import Path

import pytest

from pppauv_cosim.api import setup
from pppauv_cosim.errors import ScenarioError
from pppauv_cosim.fmu_src.pppmath.channel_core import ControllerConfig, ControllerCore
from pppauv_cosim import floor_model as F

ROOT = Path(__file__).resolve().parents[1]
FORMATION = ROOT / "scenarios" / "formation.toml"
UDD = [0.57, 0.105, 0.078, 0.064, 0.13]      # SPEC §8: sup|dUd/dt| of §6.3


def test_held_is_twice_the_continuous_residual():
    for d in UDD:
        held, _ = F.residual("ftsmdo_implicit", 0.01, d, F.HELD)
        ramp, _ = F.residual("ftsmdo_implicit", 0.01, d, F.RAMP)
        assert held == pytest.approx(0.01 * d) and ramp == pytest.approx(0.005 * d)


def test_floor_held_is_twice_the_spec_9_floor():
    """SPEC §9's [D] floor [.0224 .0041 .0031 .0025 .0051] is P2 with ½h; held input: 2×."""
    cfg = ControllerConfig()
    fl, res, texts, ps = F.floor(cfg, 0.01, lambda c: F.HELD)
    assert fl == pytest.approx([2 * x for x in ControllerCore(cfg).floor(0.01)], rel=1e-12)
    fl_r, *_ = F.floor(cfg, 0.01, lambda c: F.RAMP)
    assert fl_r == pytest.approx(ControllerCore(cfg).floor(0.01), rel=1e-12)
    # the shipped rho_inf equals the ½h floor: rho_inf*Phi* = the held band, no margin left
    assert cfg.rho_inf[0] * ps == pytest.approx(res[0], rel=0.02)


def test_observer_models():
    assert F.residual("ftsmdo_explicit", 0.01, 0.57, gamma_o=0.2)[0] == pytest.approx(0.4)
    assert F.residual("eso", 0.01, 0.07, omega0=5.0)[0] == pytest.approx((0.4 + 0.01) * 0.07)
    # gamma_o below sup|Ud|: the FT-SMDO is only ultimately bounded, + sup|dUd|/a1 (SPEC §5.1)
    lo = F.residual("ftsmdo_implicit", 0.01, 0.07, gamma_o=0.2, ud_max=2.0)[0]
    assert lo == pytest.approx(0.07 / 15 + 0.01 * 0.07)
    smdo = F.residual("smdo", 0.01, 0.07, gamma_o=2.1, lpf_tau=0.5)[0]
    slow = F.residual("smdo", 0.01, 0.07, gamma_o=2.1, lpf_tau=0.5, slow=True)[0]
    assert smdo == pytest.approx(slow + 2.1 * 0.01 / 0.5)


def test_formation_warns_that_the_margin_is_used_up():
    sysm = setup(FORMATION)
    w = [x for x in sysm.warnings if "safety factor k_s = 2" in x]
    assert len(set(w)) == 1 and "U_d held" in w[0]     # one per controller, the same text
    # on screen one short line; the numbers and the fix go to metadata.json with it
    assert "\n" not in w[0] and len(w[0]) - len(str(FORMATION)) < 220 and "metadata.json" in w[0]
    details = sysm.warning_details[w[0]]
    assert "rho_inf_x = 0.0224 < floor 0.04472" in details and "fix: raise rho_inf" in details


def test_explicit_observer_at_D_is_refused():
    with pytest.raises(ScenarioError) as ei:
        setup(FORMATION, ['formation.controller.observer="ftsmdo_explicit"',
                          "formation.controller.gamma_o=0.2"])
    msg = str(ei.value)
    assert "formation.controller.rho_inf_x" in msg and "2*gamma_o" in msg
    assert "\n" not in msg.strip()


def test_explicit_observer_warn_policy_runs_setup():
    sysm = setup(FORMATION, ['formation.controller.observer="ftsmdo_explicit"',
                             "formation.controller.gamma_o=0.2",
                             'formation.controller.floor_policy="warn"'])
    w = [x for x in sysm.warnings if "chattering band" in x]
    assert len(set(w)) == 1 and "infeasible" in w[0] and len(w[0]) - len(str(FORMATION)) < 220
    assert "2*gamma_o = 0.4" in sysm.warning_details[w[0]]


def test_warning_details_are_in_the_run_folder(tmp_path):
    import json

    from pppauv_cosim.api import run_scenario

    res = run_scenario(FORMATION, ["simulation.stop=0.05"], out_dir=tmp_path / "run", quiet=True,
                       postprocess=False)
    meta = json.loads((Path(res.run_dir) / "metadata.json").read_text())
    (line,) = {w for w in meta["warnings"] if "safety factor" in w}   # one text per controller
    assert "rho_inf_x = 0.0224 < floor 0.04472" in meta["warning_details"][line]


def test_held_input_rates_equal_the_scalar_form():
    """The τ-hold term at n states at once (numpy columns) is Vehicle.held_input_rate row by
    row: with and without a current, with a disturbance, at pitch and yaw away from zero."""
    import numpy as np

    from pppauv_cosim.fmu_src.pppmath.vehicle import Vehicle

    rng = np.random.default_rng(7)
    n, veh = 120, Vehicle()
    eta = rng.normal(size=(n, 5)) * [10, 10, 5, 0.3, 3]
    nu = rng.normal(size=(n, 5)) * [1, 0.3, 0.3, 0.2, 0.2]
    tau = rng.normal(size=(n, 5)) * [50, 50, 50, 20, 20]
    ud = rng.normal(size=(n, 5)) * 0.5
    ud[:30] = 0.0
    speed = np.abs(rng.normal(size=n)) * 0.5
    speed[::2] = 0.0
    direction = rng.uniform(-3, 3, size=n)
    got = F.held_input_rates(veh, eta, nu, tau, ud, speed, direction)
    want = np.array([veh.held_input_rate(list(eta[i]), list(nu[i]), list(tau[i]), list(ud[i]),
                                         speed[i], direction[i]) for i in range(n)])
    assert got.shape == (n, 5)
    assert np.allclose(got, want, rtol=1e-9, atol=1e-9)
    assert np.abs(want).max() > 1.0          # the rates are not all trivially zero
