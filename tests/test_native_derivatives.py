"""Input and output derivatives of the native FMUs (issue 12 item 2, FMU side).

* NativeOceanDisturbance: ``maxOutputDerivativeOrder="1"``; fmi2GetRealOutputDerivatives(order 1)
  is the analytic dU_d/dt at the last communication point (checked against a central finite
  difference of pppmath.disturbance), every other order / variable / state is an error;
* NativeAuvPlant: ``canInterpolateInputs="true"``; an order-1 derivative of a dist_* input makes
  the disturbance a ramp over the step at every RK4 stage time. Against the plant stepped in
  tiny steps, the residual per unit time of a ramp input is about ½·h·|U̇d| with the zero-order
  hold and nearly 0 with the derivative; with the disturbance FMU's own derivatives the error of
  a 0.1 s communication step shrinks by more than an order of magnitude. Setting the value again
  without a derivative resets it (bit-identical to the hold); the derivative is part of the FMU
  state. (Without derivatives the plant is bit-identical to the pythonfmu one:
  test_native_plant.py.)

The master is not involved (another piece of work wires it): direct fmpy FMU2Slave loops.
"""
from __future__ import annotations

import math

import pytest

from native_util import Inst, status

H = 0.1


@pytest.fixture(scope="module")
def fmus():
    from pppauv_cosim.fmus.build import ensure_built
    return ensure_built(["NativeAuvPlant", "NativeOceanDisturbance", "NativeFormationReference"],
                        log=None)


# ------------------------------------------------------------------- output derivatives

def test_disturbance_output_derivative_is_the_time_derivative(fmus, capsys):
    from pppauv_cosim.fmu_src.pppmath.disturbance import Disturbance
    worst = 0.0
    for prof, params in (("paper63", {"scale": 1.3, "time_offset": 4.0}),
                         ("paper61", {"u2": 0.6, "u5": 0.2})):
        f = Inst(fmus["NativeOceanDisturbance"]).start(dict(profile=prof, **params))
        amps = [params.get(f"u{i}", 1.0) for i in range(1, 6)]
        dist = Disturbance(prof, amplitudes=amps, scale=params.get("scale", 1.0),
                           time_offset=params.get("time_offset", 0.0))
        vr = f.vrs(*f.outputs)
        t, d = 0.0, 1e-4
        for k in range(400):
            got = f.fmu.getRealOutputDerivatives(vr, [1] * 5)      # at t (start: after init)
            fd = [(a - b) / (2 * d) for a, b in zip(dist.value(t + d), dist.value(t - d))]
            worst = max(worst, max(abs(x - y) for x, y in zip(got, fd)))
            f.fmu.doStep(t, 0.37)
            t += 0.37
        f.free()
    with capsys.disabled():
        print(f"\n[disturbance output derivative] max |analytic - central difference| = {worst:.2g}")
    assert worst < 1e-8


def test_output_derivative_errors(fmus):
    f = Inst(fmus["NativeOceanDisturbance"])
    vr = f.vrs("dist_x", "u1")
    assert status(f.fmu.getRealOutputDerivatives, vr[:1], [1]) == 3          # instantiated
    assert "not allowed in state 'instantiated'" in f.errors()[-1]
    f.start()
    assert status(f.fmu.getRealOutputDerivatives, vr[:1], [2]) == 3
    assert "order 2 for 'dist_x' is outside 1..1" in f.errors()[-1]
    assert status(f.fmu.getRealOutputDerivatives, vr[1:], [1]) == 3 and "not an output" in f.errors()[-1]
    assert status(f.fmu.setRealInputDerivatives, vr[:1], [1], [0.0]) == 3
    assert "canInterpolateInputs = false" in f.errors()[-1]
    f.free()
    p = Inst(fmus["NativeAuvPlant"]).start()
    assert status(p.fmu.getRealOutputDerivatives, p.vrs("x"), [1]) == 3
    assert "maxOutputDerivativeOrder = 0" in p.errors()[-1]
    p.free()


# -------------------------------------------------------------------- input derivatives

PLANT = dict(u0=0.5, max_internal_step=0.01)
RAMP = {"dist_x": (0.02, 0.05)}      # value at 0 [m/s2], slope [m/s3]
OUT = ["x", "y", "z", "u", "v", "w"]


def test_plant_ramp_input_derivative_against_tiny_steps(fmus, capsys):
    """From the same states along a trajectory: one step of h = 0.1 s with the ramp held (ZOH) or
    with its derivative, against 100 steps of 0.001 s. The velocity residual per unit time,
    |nu(h) - nu_fine(h)| / h, is the mean input error over the step: about 1/2 h |dUd/dt| held,
    about 0 with the derivative (what remains, 1/100 of it, is the tiny-step reference's own hold
    error). The ramp is on dist_x at zero attitude, where U_d enters u directly."""
    p = Inst(fmus["NativeAuvPlant"]).start(PLANT)
    vr = p.vrs(*RAMP)
    nvr = p.vrs("u")
    value = lambda t: [a + b * t for a, b in RAMP.values()]
    slope = [b for _, b in RAMP.values()]
    ratios = {"zoh": [], "der": []}
    t = 0.0
    for seg in range(8):
        s = p.fmu.getFMUstate()
        for j in range(100):                                  # the tiny-step reference
            p.fmu.setReal(vr, value(t + j * 0.001))
            p.fmu.doStep(t + j * 0.001, 0.001)
        fine = p.fmu.getReal(nvr)
        for kind in ("zoh", "der"):
            p.fmu.setFMUstate(s)
            p.fmu.setReal(vr, value(t))
            if kind == "der":
                p.fmu.setRealInputDerivatives(vr, [1], slope)
            p.fmu.doStep(t, H)
            got = p.fmu.getReal(nvr)
            # per channel: residual per unit time over 1/2 h |dUd/dt| of the channel's input
            ratios[kind] += [abs(g - f) / H / (0.5 * H * b) for g, f, b in zip(got, fine, slope)]
        p.fmu.setFMUstate(s)                                  # continue with the held input
        p.fmu.freeFMUstate(s)
        for j in range(3):
            p.fmu.setReal(vr, value(t))
            p.fmu.doStep(t, H)
            t += H
    p.free()
    with capsys.disabled():
        print(f"\n[plant ramp input] h = {H} vs 100 x 0.001 s, 8 states: velocity residual per "
              f"second / (1/2 h |dUd/dt|) = {min(ratios['zoh']):.3f} .. {max(ratios['zoh']):.3f} "
              f"held (ZOH), {max(ratios['der']):.2g} with the input derivative")
    assert all(0.95 < r < 1.05 for r in ratios["zoh"])
    # what is left with the derivative is the reference's own hold error (hf / h = 1/100)
    assert max(ratios["der"]) < 0.015


def test_plant_with_the_disturbance_fmus_output_derivatives(fmus, capsys):
    """Master loop by hand: disturbance FMU -> plant (dist_x, dist_y, dist_z), h = 0.1 s, with and
    without the disturbance's output derivatives, against h = 0.002 s."""
    chans = ["dist_x", "dist_y", "dist_z"]

    def loop(h, T, derivative):
        d = Inst(fmus["NativeOceanDisturbance"]).start({"profile": "paper63", "scale": 0.05})
        p = Inst(fmus["NativeAuvPlant"]).start(PLANT)
        dvr, pvr = d.vrs(*chans), p.vrs(*chans)
        for k in range(round(T / h)):
            t = k * h
            p.fmu.setReal(pvr, d.fmu.getReal(dvr))
            if derivative:
                p.fmu.setRealInputDerivatives(pvr, [1] * 3,
                                              d.fmu.getRealOutputDerivatives(dvr, [1] * 3))
            d.fmu.doStep(t, h)
            p.fmu.doStep(t, h)
        out = p.get(*OUT)
        d.free()
        p.free()
        return out

    T = 40.0
    fine = loop(0.002, T, True)
    e_zoh = max(abs(a - b) for a, b in zip(loop(H, T, False), fine))
    e_der = max(abs(a - b) for a, b in zip(loop(H, T, True), fine))
    with capsys.disabled():
        print(f"\n[plant + disturbance FMU] h = {H}, 40 s: max |error| of x..w vs h = 0.002: "
              f"ZOH {e_zoh:.3g}, with output->input derivatives {e_der:.3g} "
              f"(ratio {e_zoh / e_der:.0f})")
    assert e_der * 20 < e_zoh


def test_value_without_derivative_resets_it_and_state_keeps_it(fmus):
    path = fmus["NativeAuvPlant"]
    a, b = Inst(path, "a").start(PLANT), Inst(path, "b").start(PLANT)
    vr = a.vrs("dist_x")
    for k in range(50):
        t = k * H
        a.fmu.setReal(vr, [0.1 * t])
        a.fmu.setRealInputDerivatives(vr, [1], [0.1])
        a.fmu.setReal(vr, [0.1 * t])                      # set again: derivative back to 0
        b.fmu.setReal(vr, [0.1 * t])
        a.fmu.doStep(t, H)
        b.fmu.doStep(t, H)
    assert a.get(*OUT) == b.get(*OUT)                     # bit for bit the hold
    # the derivative is part of the FMU state
    a.fmu.setRealInputDerivatives(vr, [1], [0.3])
    s = a.fmu.getFMUstate()
    a.fmu.doStep(5.0, H)
    ref = a.get(*OUT)
    a.fmu.setFMUstate(s)
    a.fmu.doStep(5.0, H)
    assert a.get(*OUT) == ref != b.get(*OUT)
    a.fmu.freeFMUstate(s)
    a.free()
    b.free()


def test_input_derivative_calls(fmus):
    p = Inst(fmus["NativeAuvPlant"], logging=True)
    f = p.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    dx, tx, x, w = p.vrs("dist_x", "tau_X", "x", "W")
    f.setRealInputDerivatives([dx], [1], [0.5])           # allowed in initialization mode
    assert status(f.setRealInputDerivatives, [x], [1], [1.0]) == 3 and "not an input" in p.errors()[-1]
    assert status(f.setRealInputDerivatives, [w], [1], [1.0]) == 3 and "not an input" in p.errors()[-1]
    assert status(f.setRealInputDerivatives, [dx], [0], [1.0]) == 3 and "must be >= 1" in p.errors()[-1]
    assert status(f.setRealInputDerivatives, [dx], [1], [math.nan]) == 3
    f.exitInitializationMode()
    n = len(p.log)
    f.setRealInputDerivatives([tx], [1], [1.0])           # held input: warning, ignored
    f.setRealInputDerivatives([dx], [2], [1.0])           # order 2: warning, ignored
    warn = [m for s, m in p.log[n:] if s == 1]
    assert len(warn) == 2 and "held over the step" in warn[0] and "only order 1" in warn[1]
    f.doStep(0.0, H)
    md = p.md.coSimulation
    assert md.canInterpolateInputs and md.maxOutputDerivativeOrder in (0, None)
    p.free()
    r = Inst(fmus["NativeFormationReference"]).start()
    assert status(r.fmu.setRealInputDerivatives, [0], [1], [0.0]) == 3
    assert status(r.fmu.getRealOutputDerivatives, [0], [1]) == 3
    r.free()
