"""NativeAcousticLink and NativeFollowerReference: the acoustic link and the follower's slot of
SPEC §13.1 as native C FMUs, twins of the pythonfmu AcousticLink and FollowerReference.

* variables generated from the twins (every attribute of every variable equal, ModelStructure);
* a link feeding a follower reference, driven by a leader that leaves the circle and a receiver
  that moves (range delay jitter): Real and Integer outputs equal the Python twins' bit for bit,
  for the default link, quantization with heavy loss, an instant switch (blend 0) and the ideal
  link; and equal to pppmath.acoustic driven directly;
* FMU state round trips bit for bit (the packets in flight and the blend included);
* bad parameters are fmi2Error naming the parameter; no libpython in the shared libraries;
* scenarios/formation_acoustic.toml records the same values with the pythonfmu link blocks.
"""
from __future__ import annotations

import math

import pytest

from native_util import Inst, ldd, shared_library, status, variable_table

PAIRS = (("NativeAcousticLink", "AcousticLink"), ("NativeFollowerReference", "FollowerReference"))
STATE = ("x", "y", "z", "theta", "psi", "x_dot", "y_dot", "z_dot", "theta_dot", "psi_dot")
L_OUT = tuple(f"L_{n}" for n in STATE) + ("L_time",)
COUNTS = ("packets_sent", "packets_received", "packets_lost")


@pytest.fixture(scope="module")
def fmus():
    from pppauv_cosim.fmus.build import ensure_built
    return ensure_built([n for p in PAIRS for n in p], log=None)


def leader(t):
    """A leader off the circle: a wobble on the helix (values and consistent rates)."""
    w = 2 * math.pi / 1000
    x = 60 * math.cos(w * t) + 3 * math.sin(0.05 * t)
    y = 60 * math.sin(w * t)
    xd = -60 * w * math.sin(w * t) + 0.15 * math.cos(0.05 * t)
    yd = 60 * w * math.cos(w * t)
    psi = math.atan2(yd, xd) + 0.02 * math.sin(0.3 * t)
    return [x, y, 0.03 * t, 0.01 * math.sin(0.1 * t), psi, xd, yd, 0.03, 0.001 * math.cos(0.1 * t),
            w + 0.006 * math.cos(0.3 * t)]


def receiver(t):
    return [55 + 20 * math.sin(0.02 * t), -3 + 15 * math.cos(0.013 * t), 0.5]


def chain(link_fmu, ref_fmu, n, h=0.01, link_params=None, ref_params=None):
    """Drive link -> reference as the master does (each reads the other's outputs at t)."""
    lk = Inst(link_fmu, "link").start(link_params)
    rf = Inst(ref_fmu, "ref").start(ref_params)
    vr_in = lk.vrs(*STATE, "rx_x", "rx_y", "rx_z")
    vr_lout, vr_cnt = lk.vrs(*L_OUT), lk.vrs(*COUNTS)
    vr_rin, vr_rout = rf.vrs(*L_OUT), rf.vrs(*rf.outputs)
    rows = []
    for k in range(n):
        t = k * h
        lk.fmu.setReal(vr_in, leader(t) + receiver(t))
        rf.fmu.setReal(vr_rin, lk.fmu.getReal(vr_lout))
        lk.fmu.doStep(t, h)
        rf.fmu.doStep(t, h)
        rows.append(lk.fmu.getReal(vr_lout) + lk.fmu.getInteger(vr_cnt) + rf.fmu.getReal(vr_rout))
    for f in (lk, rf):
        f.fmu.terminate()
        f.free()
    return rows


CASES = {
    "default": ({}, {}),
    "quantized-lossy": ({"loss": 0.5, "seed": 7, "quantize_position": 0.25,
                         "quantize_angle": 0.01, "period": 1.0, "latency": 1.7},
                        {"a": -2.0, "b": -4.0, "blend_time": 0.8}),
    "switch": ({"period": 5.0, "range_delay": False}, {"blend_time": 0.0}),
    "ideal": ({"period": 0.01, "latency": 0.0, "range_delay": False, "loss": 0.0},
              {"blend_time": 0.0}),
}


@pytest.mark.parametrize("name, twin", PAIRS)
def test_model_description_equals_the_twin(fmus, name, twin):
    nat, py = variable_table(fmus[name]), variable_table(fmus[twin])
    assert nat[0] == py[0] and nat[1:4] == py[1:4]
    md = nat[4]
    assert md.coSimulation.modelIdentifier == name and md.coSimulation.canGetAndSetFMUstate


@pytest.mark.parametrize("case", list(CASES))
def test_chain_equals_the_python_twins(fmus, case, capsys):
    lp, rp = CASES[case]
    n = 6000 if case != "ideal" else 1500
    a = chain(fmus["AcousticLink"], fmus["FollowerReference"], n, link_params=lp, ref_params=rp)
    b = chain(fmus["NativeAcousticLink"], fmus["NativeFollowerReference"], n, link_params=lp,
              ref_params=rp)
    sent, received, lost = a[-1][11:14]
    with capsys.disabled():
        print(f"\n[native acoustic {case}] {n} steps: packets sent {sent}, received {received}, "
              f"lost {lost}; {'bit-identical' if a == b else 'DIFFERENT'}")
    assert received > 0 and sent >= received + lost
    assert a == b


def test_chain_equals_the_math_module(fmus):
    from pppauv_cosim.fmu_src.pppmath.acoustic import AcousticLinkCore, FollowerCore
    from pppauv_cosim.fmu_src.pppmath.reference import HelixPath, slot_offset
    h, n = 0.01, 3000
    got = chain(fmus["NativeAcousticLink"], fmus["NativeFollowerReference"], n)
    link = AcousticLinkCore()
    core = FollowerCore(HelixPath(), *slot_offset(5.0, math.pi / 4, 1), 1.0)
    held = (-1.0, [0.0] * 10)
    for k in range(n):
        t = k * h
        l_time, vals = held
        link.step(t, h, leader(t), receiver(t))
        z1, z2, z3, age = core.step(t, h, l_time, vals)
        if link.held is not None:
            held = link.held
        row = list(held[1]) + [held[0]] + [link.sent, link.received, link.lost] + z1 + z2 + z3 + [age]
        assert got[k] == row, k


@pytest.mark.parametrize("name", ["NativeAcousticLink", "NativeFollowerReference"])
def test_state_round_trip_is_bit_identical(fmus, name):
    lk = Inst(fmus["NativeAcousticLink"], "l").start({"latency": 1.5, "period": 0.5})
    rf = Inst(fmus["NativeFollowerReference"], "r").start()
    f = lk if name == "NativeAcousticLink" else rf

    def go(k0, n):
        out = []
        for k in range(k0, k0 + n):
            t = k * 0.01
            lk.set(dict(zip(STATE + ("rx_x", "rx_y", "rx_z"), leader(t) + receiver(t))))
            rf.set(dict(zip(L_OUT, lk.get(*L_OUT))))
            lk.fmu.doStep(t, 0.01)
            rf.fmu.doStep(t, 0.01)
            out.append(f.get(*f.outputs))
        return out
    go(0, 260)                       # packets in flight, a blend running
    s = f.fmu.getFMUstate()
    other = lk if f is rf else rf
    so = other.fmu.getFMUstate()
    ref = go(260, 200)
    f.fmu.setFMUstate(s)
    other.fmu.setFMUstate(so)
    assert go(260, 200) == ref
    blob = f.fmu.serializeFMUstate(s)
    f.fmu.setFMUstate(f.fmu.deSerializeFMUstate(blob))
    other.fmu.setFMUstate(so)
    assert go(260, 200) == ref
    lk.free()
    rf.free()


@pytest.mark.parametrize("name, params, words", [
    ("NativeAcousticLink", {"period": 0.0}, "parameter period = 0 s must be > 0 (SPEC §13.1)"),
    ("NativeAcousticLink", {"loss": 1.5}, "parameter loss = 1.5 must be in [0, 1]"),
    ("NativeAcousticLink", {"latency": -1.0}, "parameter latency = -1 s must be >= 0"),
    ("NativeFollowerReference", {"blend_time": -1.0}, "parameter blend_time = -1 s must be >= 0"),
    ("AcousticLink", {"loss": -0.1}, "parameter loss = -0.1 must be in [0, 1]"),
    ("FollowerReference", {"R0": 0.0}, "must be > 0"),
])
def test_bad_parameters_are_errors_naming_the_parameter(fmus, name, params, words):
    f = Inst(fmus[name], logging=True)
    f.fmu.setupExperiment(startTime=0.0)
    f.fmu.enterInitializationMode()
    f.set(params)
    assert status(f.fmu.exitInitializationMode) in (0, 3)
    assert status(f.fmu.doStep, 0.0, 0.01) in (2, 3)    # pythonfmu: discard, native: error
    assert any(words in m for m in f.errors()), f.errors()
    f.free()


@pytest.mark.parametrize("name", ["NativeAcousticLink", "NativeFollowerReference"])
def test_no_python_in_the_shared_library(fmus, name, tmp_path):
    text = ldd(shared_library(fmus[name], tmp_path)).lower()
    assert "libm" in text and "python" not in text and "numpy" not in text


@pytest.mark.parametrize("name", ["NativeAcousticLink", "NativeFollowerReference"])
def test_compiles_without_warnings_even_pedantic(name, tmp_path):
    from pppauv_cosim.fmus import native_build as nb
    spec = nb.spec_of(name)
    nb.generate(name, tmp_path, "{test}")
    diag = nb.compile_shared([nb.COMMON / "fmi2_slave.c", *spec.source_files], tmp_path / "x.so",
                             None, [tmp_path, spec.dir, nb.COMMON, nb.fmi_headers_dir()],
                             extra_flags=["-pedantic", "-Werror"])
    assert diag.strip() == ""


def test_scenario_with_python_and_native_link_blocks_records_the_same(tmp_path):
    """scenarios/formation_acoustic.toml (native link blocks) against the same file with the
    pythonfmu AcousticLink and FollowerReference: every recorded value bit for bit, over the
    first two packet arrivals."""
    import csv
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    text = (root / "scenarios" / "formation_acoustic.toml").read_text()
    py = text.replace('link = "builtin:NativeAcousticLink"', 'link = "builtin:AcousticLink"')
    py = py.replace('follower_reference = "builtin:NativeFollowerReference"',
                    'follower_reference = "builtin:FollowerReference"')
    assert py.count("builtin:Native") == text.count("builtin:Native") - 2
    (tmp_path / "py.toml").write_text(py)
    out = {}
    for tag, path in (("native", root / "scenarios" / "formation_acoustic.toml"),
                      ("python", tmp_path / "py.toml")):
        d = tmp_path / tag
        r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", "run", str(path), "--stop",
                            "13", "--out", str(d), "-q", "--no-postprocess"], capture_output=True,
                           text=True, cwd=str(root), timeout=300)
        assert r.returncode == 0, r.stdout + r.stderr
        with open(d / "timeseries.csv") as fh:
            out[tag] = list(csv.reader(fh))
    head = out["native"][0]
    assert "f1_link.L_time" in head and "f2_ref.age" in head
    j = head.index("f1_link.packets_received")
    assert out["native"][-1][j] == "2"                # packets of 10 s and 12 s arrived
    assert out["native"] == out["python"]
