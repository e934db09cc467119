"""AuvPlant FMU through fmpy (FMU-CONTRACT §1, SPEC §1)."""
import math

import pytest

from fmi_util import Loaded
from pppauv_cosim.fmu_src.pppmath import vehicle as V

STATE = ["x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r"]


def test_tau_zero_moving_with_the_current_drifts_exactly_with_it(fmus):
    """τ = 0, neutral buoyancy, zero relative velocity: an equilibrium, η̇ = V_c for ever (SPEC §1:
    all hydrodynamics act on ν_r = ν − ν_c)."""
    speed, direction = 0.5, math.radians(30)
    p = Loaded(fmus["AuvPlant"]).init(B=299.0, u0=speed * math.cos(direction),
                                      v0=speed * math.sin(direction))
    p.set({"current_speed": speed, "current_direction": direction})
    for _ in range(100):
        p.step(1.0)
    x, y, z, theta, psi = p.get("x", "y", "z", "theta", "psi")
    p.free()
    assert x == pytest.approx(100 * speed * math.cos(direction), rel=1e-9)
    assert y == pytest.approx(100 * speed * math.sin(direction), rel=1e-9)
    assert abs(z) < 1e-9 and abs(theta) < 1e-9 and abs(psi) < 1e-9


def test_tau_zero_from_rest_is_carried_along_by_the_current(fmus):
    """From rest over ground, drag accelerates the vehicle toward the current's velocity."""
    speed, direction = 0.5, math.radians(30)
    p = Loaded(fmus["AuvPlant"]).init(B=299.0)
    p.set({"current_speed": speed, "current_direction": direction})
    vc = (speed * math.cos(direction), speed * math.sin(direction))
    gaps = []
    for _ in range(4):
        for _ in range(50):
            p.step(1.0)
        xd, yd = p.get("x_dot", "y_dot")
        gaps.append(math.hypot(xd - vc[0], yd - vc[1]))
    x, y = p.get("x", "y")
    p.free()
    assert gaps == sorted(gaps, reverse=True) and gaps[-1] < 0.25 * speed
    assert math.atan2(y, x) == pytest.approx(direction, abs=0.15)


def test_plant_matches_math_module(fmus):
    """The FMU integrates exactly the math module's RK4 with sub-steps <= max_internal_step."""
    p = Loaded(fmus["AuvPlant"]).init(psi0=0.3, u0=1.0, max_internal_step=0.005)
    tau = [10.0, -2.0, 1.0, 0.3, -0.1]
    p.set(dict(zip(["tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N"], tau)))
    p.set({"dist_x": 0.1, "current_speed": 0.2, "current_direction": 0.5})
    veh = V.Vehicle()
    eta, nu = [0, 0, 0, 0, 0.3], [1.0, 0, 0, 0, 0]
    for _ in range(100):
        p.step(0.01)
        for _ in range(2):
            eta, nu = veh.rk4_step(eta, nu, tau, [0.1, 0, 0, 0, 0], 0.2, 0.5, 0.005)
    got = p.get(*STATE)
    p.free()
    assert got == pytest.approx(eta + nu, abs=1e-13)


def test_get_set_state_restores(fmus):
    p = Loaded(fmus["AuvPlant"]).init(u0=1.0, psi0=0.2)
    p.set({"tau_X": 5.0, "tau_N": 0.1})
    for _ in range(50):
        p.step(0.05)
    s = p.fmu.getFMUstate()
    t1 = p.t
    for _ in range(20):
        p.step(0.05)
    a = p.get(*STATE)
    p.fmu.setFMUstate(s)
    p.t = t1
    for _ in range(20):
        p.step(0.05)
    b = p.get(*STATE)
    # serialized round trip too
    p.fmu.setFMUstate(p.fmu.deSerializeFMUstate(p.fmu.serializeFMUstate(s)))
    p.t = t1
    for _ in range(20):
        p.step(0.05)
    c = p.get(*STATE)
    p.fmu.freeFMUstate(s)
    p.free()
    assert a == b == c
    assert p.md.coSimulation.canGetAndSetFMUstate and p.md.coSimulation.canSerializeFMUstate


def test_instances_are_independent(fmus):
    a = Loaded(fmus["AuvPlant"], "a").init(u0=1.0)
    b = Loaded(fmus["AuvPlant"], "b").init(u0=0.0, psi0=1.0)
    a.set({"tau_X": 10.0})
    for _ in range(10):
        a.step(0.1)
        b.step(0.1)
    xa, = a.get("x")
    xb, yb = b.get("x", "y")
    a.free(), b.free()
    assert xa > 1.0
    assert abs(xb) < 1e-3 and abs(yb) < 1e-3


_THETA_CHILD = """
import sys
sys.path.insert(0, sys.argv[2])
from fmpy.fmi1 import FMICallException
from fmi_util import Loaded
p = Loaded(sys.argv[1], logging=True)
p.set({"theta0": 1.3})
p.fmu.exitInitializationMode()
try:
    p.step(0.01)
except FMICallException:
    print("doStep refused")
p.fmu.freeInstance()   # must not crash after the error
print("freed")
"""


def test_theta_beyond_theta_max_is_an_error_not_a_crash(fmus):
    """In a process of its own: the pytest process has run many pythonfmu instances by now, and
    pythonfmu 0.7.0's own faults after a model error (a free or a later call can segfault, see
    docs/fmus-in-other-tools.md) would end the whole session instead of this test."""
    import subprocess
    import sys
    from pathlib import Path
    r = subprocess.run([sys.executable, "-c", _THETA_CHILD, str(fmus["AuvPlant"]),
                        str(Path(__file__).parent)], capture_output=True, text=True, timeout=120)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert "theta_max" in out and "doStep refused" in out and "freed" in out, out


def test_non_finite_input_is_refused(fmus):
    from fmpy.fmi1 import FMICallException
    p = Loaded(fmus["AuvPlant"], logging=True).init()
    p.set({"tau_X": float("nan")})
    with pytest.raises(FMICallException):
        p.step(0.01)
    p.fmu.freeInstance()
