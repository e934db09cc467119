"""Gauss–Seidel and Jacobi on the real FMUs differ only as the one-step delay explains (issue 3).

Each orchestrator run is compared with the same closed loop computed by direct calls of the
fmu_src math (fmu_src.pppmath.harness.run_auv_loop): Gauss–Seidel with no delay, Jacobi with τ
applied one macro step late.
"""
import math

import numpy as np
import pytest

from pppauv_cosim.fmu_src.pppmath.harness import run_auv_loop
from pppauv_cosim import run_scenario

CH = ["x", "y", "z", "theta", "psi"]
ST = ["x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r"]


def _scenario(alg):
    return {
        "name": f"one_auv_{alg}",
        "simulation": {"stop": 10.0, "step": 0.01, "algorithm": alg, "output_interval": 0.01},
        "fmus": {"plant": "builtin:AuvPlant", "controller": "builtin:PPController",
                 "reference": "builtin:FormationReference", "disturbance": "builtin:OceanDisturbance"},
        "instances": {
            "auv": {"fmu": "plant", "parameters": {"x0": 58.0, "y0": -3.0, "z0": 1.0,
                                                   "theta0": 0.1, "psi0": 1.2, "u0": 0.3},
                    "start": {"current_speed": 0.5, "current_direction": math.radians(30)}},
            "ctrl": {"fmu": "controller", "parameters": {"current_known": True,
                                                         "nom_current_speed": 0.5,
                                                         "nom_current_direction": math.radians(30)}},
            "ref": {"fmu": "reference", "parameters": {"side": 1}},
            "dist": {"fmu": "disturbance", "parameters": {"profile": "paper63"}},
        },
        "connect_by_name": [{"from": "ref", "to": "ctrl"}, {"from": "auv", "to": "ctrl"},
                            {"from": "ctrl", "to": "auv"}, {"from": "dist", "to": "auv"}],
    }


@pytest.mark.parametrize("alg,delay", [("gauss-seidel", 0), ("jacobi", 1)])
def test_master_equals_direct_math_with_the_algorithms_delay(fmus, tmp_path, alg, delay):
    res = run_scenario(_scenario(alg), out_dir=tmp_path / alg, postprocess=False)
    assert res.status == "ok"
    ref = run_auv_loop(h=0.01, T=10.0, eta0=(58.0, -3.0, 1.0, 0.1, 1.2), nu0=(0.3, 0, 0, 0, 0),
                       side=1, current=(0.5, math.radians(30)), current_known=True, delay=delay)
    s = res.series
    n = len(ref["t"])
    # the record at t_k holds the plant state at t_k and the controller outputs of its step
    # [t_k-1, t_k), i.e. computed from the inputs at t_k-1 (FMI: outputs after doStep(t, h))
    for i, c in enumerate(ST[:5]):
        got = s[f"auv.{c}"][:n]
        assert np.max(np.abs(got - ref["eta"][:, i])) < 1e-9, c
    for i, c in enumerate(CH):
        got = s[f"ctrl.e_{c}"][1:n]
        assert np.max(np.abs(got - ref["e"][:-1, i])) < 1e-9, c
        got = s[f"ctrl.U_{c}"][1:n]
        assert np.max(np.abs(got - ref["U"][:-1, i])) < 1e-9, c


def test_gauss_seidel_and_jacobi_differ_by_the_delay_only(fmus, tmp_path):
    """The two masters' trajectories differ (the delay matters) ..."""
    a = run_auv_loop(T=10.0, eta0=(58.0, -3.0, 1.0, 0.1, 1.2), side=1, delay=0)
    b = run_auv_loop(T=10.0, eta0=(58.0, -3.0, 1.0, 0.1, 1.2), side=1, delay=1)
    assert np.max(np.abs(a["eta"] - b["eta"])) > 1e-4
