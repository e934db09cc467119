"""The compiled master loop (execution/cloop.c, issue 10 item 5) against the Python master, the
reference: the same timeseries.csv bytes, the same status.json for failures, the heartbeat's
step_timeout in the worker for a native FMU that hangs, and the fallbacks.

Every run here goes through a worker process (or an own process for pythonfmu state)."""
from __future__ import annotations

import json
import os
import shutil
import sys
import textwrap
import uuid
import zipfile

import pytest

from cosim_util import ROOT_DIR, fixture_fmus, write  # noqa: F401
from test_faults import fault_toml, status_of
from pppauv_cosim.execution import cloop
from pppauv_cosim.execution.run import run_scenario

SCEN = ROOT_DIR / "scenarios"
#: status.json fields that differ between two runs of the same thing (process, clock, which loop)
VOLATILE = {"pid", "worker_pid", "wall_time", "realtime_factor", "master", "traceback"}

needs_cc = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                              reason="no C compiler: the compiled loop is not available")


def _pair(tmp_path, scenario, overrides, isolate=True):
    """(python result, compiled result) of the same scenario."""
    out = {}
    for mode in ("python", "compiled"):
        out[mode] = run_scenario(scenario, list(overrides) + [f'simulation.master="{mode}"'],
                                 out_dir=tmp_path / mode, postprocess=False, isolate=isolate)
    return out["python"], out["compiled"]


def _same_csv(a, b):
    ta = (a.run_dir / "timeseries.csv").read_bytes()
    tb = (b.run_dir / "timeseries.csv").read_bytes()
    assert ta == tb, "timeseries.csv differs between the Python and the compiled master"
    return ta


@needs_cc
@pytest.mark.parametrize("scenario", ["formation.toml", "formation_native.toml"])
def test_formation_60s_is_byte_identical(tmp_path, scenario):
    py, co = _pair(tmp_path, SCEN / scenario, ["simulation.stop=60"])
    assert py.ok and co.ok, (py.message, co.message)
    assert status_of(py.run_dir)["master"] == "python"
    assert status_of(co.run_dir)["master"] == "compiled"
    text = _same_csv(py, co)
    assert text.count(b"\n") == 602
    sp, sc = status_of(py.run_dir), status_of(co.run_dir)
    assert sp["timeseries_sha256"] == sc["timeseries_sha256"]


@needs_cc
@pytest.mark.parametrize("variant", [
    ['simulation.algorithm="jacobi"'],
    ["instances.leader_dist.rate=3", "instances.f1_ref.rate=2", "simulation.stop=10.07"],
    ['simulation.algorithm="jacobi"', "instances.f2_dist.rate=4", "simulation.stop=10.05",
     "simulation.output_interval=0.03"],
    # a rate past the run (steps at m = 0 only); once made the C loop divide by zero (SIGFPE)
    ["instances.f1_dist.rate=1e308", "simulation.stop=1"],
])
def test_jacobi_and_multirate_are_byte_identical(tmp_path, variant):
    ov = ["simulation.stop=10"] + variant
    py, co = _pair(tmp_path, SCEN / "formation_native.toml", ov)
    assert py.ok and co.ok, (py.message, co.message)
    assert status_of(co.run_dir)["master"] == "compiled"
    _same_csv(py, co)


def _same_status(a, b):
    sa, sb = status_of(a.run_dir), status_of(b.run_dir)
    assert sb["master"] == "compiled" and sa["master"] == "python"
    ka = {k: v for k, v in sa.items() if k not in VOLATILE}
    kb = {k: v for k, v in sb.items() if k not in VOLATILE}
    assert ka == kb
    return sb


@needs_cc
@pytest.mark.parametrize("model,params,kind", [
    ("FixtureRaises", "{ fail_time = 0.5 }", "fmi_status"),
    ("FixtureNan", "{ nan_time = 0.35 }", "non_finite"),
])
def test_failures_report_the_same_status(tmp_path, fixture_fmus, model, params, kind):
    p = write(tmp_path, fault_toml(fixture_fmus, tmp_path / "runs", model, params))
    py, co = _pair(tmp_path, p, [])
    st = _same_status(py, co)
    assert st["kind"] == kind and st["instance"] == "bad" and st["status"] == "failed"
    _same_csv(py, co)


@needs_cc
def test_nonfinite_recorded_only_value_reports_the_same_status(tmp_path, fixture_fmus):
    """A NaN in an output that is recorded but not connected fails at the sample, as in Python."""
    p = write(tmp_path, f"""
        [simulation]
        stop = 1.0
        step = 0.1
        output_interval = 0.2
        [fmus]
        bad = "{fixture_fmus['FixtureNan']}"
        integ = "{fixture_fmus['FixtureIntegrator']}"
        [instances.plant]
        fmu = "integ"
        [instances.bad]
        fmu = "bad"
        parameters = {{ nan_time = 0.35 }}
        [outputs]
        directory = "{tmp_path / 'runs'}"
        """)
    py, co = _pair(tmp_path, p, [])
    st = _same_status(py, co)
    assert (st["kind"], st["variable"], st["time"]) == ("non_finite", "y", pytest.approx(0.4))
    _same_csv(py, co)


# ------------------------------------------------------------------ a native FMU that hangs

def _native_hang_fmu(folder):
    from pppauv_cosim.fmus import platforms as P

    plat = P.host_platform()
    if plat != "linux64":
        pytest.skip("the native hang fixture is built for linux64 here")
    name = "NativeHang"
    lib = folder / f"{name}.so"
    P.compile_shared([ROOT_DIR / "tests" / "fmus" / "native_hang.c"], lib, plat)
    md = textwrap.dedent(f"""\
        <?xml version="1.0" encoding="UTF-8"?>
        <fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{{{uuid.uuid4()}}}"
            variableNamingConvention="flat" numberOfEventIndicators="0">
          <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"/>
          <ModelVariables>
            <ScalarVariable name="hang_time" valueReference="0" causality="parameter" variability="tunable"><Real start="1e300"/></ScalarVariable>
            <ScalarVariable name="fail_time" valueReference="1" causality="parameter" variability="tunable"><Real start="1e300"/></ScalarVariable>
            <ScalarVariable name="y" valueReference="2" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
          </ModelVariables>
          <ModelStructure><Outputs><Unknown index="3" dependencies=""/></Outputs></ModelStructure>
        </fmiModelDescription>
        """)
    fmu = folder / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", md)
        zf.write(lib, f"binaries/linux64/{name}.so")
    return fmu


@needs_cc
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork-based worker, linux64")
def test_hanging_native_fmu_is_killed_by_the_step_timeout(tmp_path, fixture_fmus):
    fx = dict(fixture_fmus, NativeHang=_native_hang_fmu(tmp_path))
    p = write(tmp_path, fault_toml(fx, tmp_path / "runs", "NativeHang", "{ hang_time = 0.5 }",
                                   "step_timeout = 0.3"))
    r = run_scenario(p, isolate=True, out_dir=tmp_path / "hang")
    st = status_of(r.run_dir)
    assert (st["status"], st["instance"], st["model"], st["kind"], st["phase"]) == (
        "failed", "bad", "NativeHang", "step_timeout", "run")
    assert st["time"] == pytest.approx(0.5) and st["step"] == 5 and st["steps_done"] == 5
    assert st["how"]["killed_by_supervisor"] == "SIGKILL"
    assert "while stepping 'bad' (NativeHang) in macro step 5 at t = 0.5" in st["message"]
    assert st["rows"] == 6 and r.exit_code == 1
    assert len((r.run_dir / "timeseries.csv").read_text().splitlines()) == 7


@needs_cc
def test_native_fmi_error_reports_the_same_status(tmp_path, fixture_fmus):
    fx = dict(fixture_fmus, NativeHang=_native_hang_fmu(tmp_path))
    p = write(tmp_path, fault_toml(fx, tmp_path / "runs", "NativeHang", "{ fail_time = 0.3 }"))
    py, co = _pair(tmp_path, p, [])
    st = _same_status(py, co)
    assert (st["kind"], st["how"]["call"], st["instance"]) == ("fmi_status", "fmi2DoStep", "bad")
    assert st["time"] == pytest.approx(0.3)
    assert "native fixture failure on purpose" in st["message"]
    _same_csv(py, co)


# -------------------------------------------------------------- FMI input derivatives

@needs_cc
@pytest.mark.parametrize("variant", [
    ["simulation.stop=60"],
    ["simulation.stop=10", 'simulation.algorithm="jacobi"'],
    ["simulation.stop=10.07", "instances.leader_dist.rate=3", "instances.f1.rate=2"],
])
def test_native_formation_with_input_derivatives_is_byte_identical(tmp_path, variant):
    """NativeOceanDisturbance -> NativeAuvPlant pass derivatives ("auto", the default): the C
    loop makes the derivative calls itself, and the text is the Python master's."""
    ov = variant + ['simulation.input_derivatives="auto"']
    py, co = _pair(tmp_path, SCEN / "formation_native.toml", ov)
    assert py.ok and co.ok, (py.message, co.message)
    assert status_of(co.run_dir)["master"] == "compiled"
    meta = json.loads((co.run_dir / "metadata.json").read_text())
    assert len(meta["input_derivatives"]["links"]) == 15
    text = _same_csv(py, co)
    held = run_scenario(SCEN / "formation_native.toml",
                        ov + ['simulation.input_derivatives="off"'], out_dir=tmp_path / "off",
                        postprocess=False, isolate=True)
    assert (held.run_dir / "timeseries.csv").read_bytes() != text   # the derivatives act


def _deriv_pair(tmp_path, fmus, monkeypatch=None, feedthrough=False, **kw):
    """The C FMU pair of tests/test_input_derivatives.py (sine -> integrator); ``feedthrough``:
    the source's y declared as depending on its inputs, so Gauss-Seidel reads its derivative
    right before the integrator steps (the late reads) instead of at the step's start."""
    import test_input_derivatives as T

    if feedthrough:
        monkeypatch.setattr(T, "_outs", lambda idx: "\n".join(
            f'      <Unknown index="{i}"/>' for i in idx))
        fmus = dict(fmus, source=T._build(tmp_path / "ft", "SineSource", "SINE_SOURCE",
                                          'maxOutputDerivativeOrder="1"', T.SOURCE_VARS, (1, 4)))
    return T._scenario(tmp_path, fmus, **kw)


@pytest.fixture(scope="module")
def deriv_fmus(tmp_path_factory):
    import test_input_derivatives as T

    if shutil.which("gcc") is None or os.uname().machine != "x86_64":
        pytest.skip("needs gcc on linux64")
    tmp = tmp_path_factory.mktemp("derivfmus")
    return {"source": T._build(tmp, "SineSource", "SINE_SOURCE", 'maxOutputDerivativeOrder="1"',
                               T.SOURCE_VARS, (1, 4)),
            "ramp": T._build(tmp, "RampIntegrator", None, 'canInterpolateInputs="true"',
                             T.INTEG_VARS, (2, 3))}


@needs_cc
@pytest.mark.parametrize("algorithm,feedthrough,gain", [
    ("gauss-seidel", False, 1.0), ("jacobi", False, 1.0), ("gauss-seidel", False, -2.5),
    ("gauss-seidel", True, 1.0), ("gauss-seidel", True, 0.75), ("jacobi", True, 3.0),
])
def test_c_fmu_pair_with_derivatives_is_byte_identical(tmp_path, deriv_fmus, monkeypatch,
                                                       algorithm, feedthrough, gain):
    path = _deriv_pair(tmp_path, deriv_fmus, monkeypatch, feedthrough, gain=gain,
                       sim=f'algorithm = "{algorithm}"')
    py, co = _pair(tmp_path, path, [])
    assert py.ok and co.ok, (py.message, co.message)
    assert status_of(co.run_dir)["master"] == "compiled"
    _same_csv(py, co)
    n_set = co.series["integ.n_set"]
    assert n_set[-1] == 100 and co.series["sine.n_der"][-1] == 100    # one of each per step


@needs_cc
@pytest.mark.parametrize("feedthrough", [False, True])
def test_failing_derivative_call_reports_the_same_status(tmp_path, deriv_fmus, monkeypatch,
                                                         feedthrough):
    """fmi2GetRealOutputDerivatives of a variable the source has no derivative of (its n_der)
    returns fmi2Error: the same status.json from both loops, naming the call."""
    path = _deriv_pair(tmp_path, deriv_fmus, monkeypatch, feedthrough)
    path.write_text(path.read_text().replace('from = "sine.y"', 'from = "sine.n_der"'))
    py, co = _pair(tmp_path, path, [])
    st = _same_status(py, co)
    assert (st["kind"], st["how"]["call"], st["instance"]) == (
        "fmi_status", "fmi2GetRealOutputDerivatives", "sine")
    assert st["time"] == 0.0 and st["status"] == "failed"
    _same_csv(py, co)


@needs_cc
def test_failing_derivative_set_reports_the_same_status(tmp_path, deriv_fmus):
    """fmi2SetRealInputDerivatives returning fmi2Error (a second sine source that declares its
    frequency w an input and canInterpolateInputs, but refuses derivatives): same status.json."""
    import test_input_derivatives as T

    vars_ = T.SOURCE_VARS.replace(
        '<ScalarVariable name="w" valueReference="2" causality="parameter" variability="fixed" '
        'initial="exact"><Real start="1.0"/>',
        '<ScalarVariable name="w" valueReference="2" causality="input" variability="continuous">'
        '<Real start="1.0"/>')
    assert vars_ != T.SOURCE_VARS
    sink = T._build(tmp_path / "sink", "SineSource", "SINE_SOURCE",
                    'maxOutputDerivativeOrder="1" canInterpolateInputs="true"', vars_, (1, 4))
    p = tmp_path / "set.toml"
    p.write_text(textwrap.dedent(f"""
        [simulation]
        stop = 1.0
        step = 0.1
        output_interval = 0.1

        [fmus]
        src = "{deriv_fmus['source']}"
        sink = "{sink}"

        [instances.sine]
        fmu = "src"

        [instances.sink]
        fmu = "sink"

        [[connections]]
        from = "sine.y"
        to = "sink.w"

        [outputs]
        directory = "{tmp_path / 'runs'}"
        """))
    py, co = _pair(tmp_path, p, [])
    st = _same_status(py, co)
    assert (st["kind"], st["how"]["call"], st["instance"]) == (
        "fmi_status", "fmi2SetRealInputDerivatives", "sink")
    assert st["time"] == 0.0
    _same_csv(py, co)


# ---------------------------------------------------------------------- online metrics

@needs_cc
@pytest.mark.parametrize("variant", [
    ["simulation.stop=60"],
    ["simulation.stop=50", "metrics.windows=[[10.0, 20.0], [33.333, 45.0], [0.0, 50.0]]"],
    ["simulation.stop=45", 'simulation.algorithm="jacobi"', "instances.f1_dist.rate=3",
     "metrics.windows=[[12.345, 30.0]]"],
])
def test_online_metrics_are_identical(tmp_path, monkeypatch, variant):
    """The post-processed run (the README's main job) attaches results.online_metrics: the C
    loop fills its per-step block (no Python call per step), metrics.csv/json are the Python
    loop's byte for byte (60 s = 6000 steps: the 4096-row block is reduced mid-run)."""
    from pppauv_cosim.results import plots

    monkeypatch.setattr(plots, "make_plots", lambda *a, **k: None)   # figures: not compared
    out = {}
    for mode in ("python", "compiled"):
        r = run_scenario(SCEN / "formation_native.toml",
                         variant + [f'simulation.master="{mode}"'], out_dir=tmp_path / mode)
        assert r.ok, r.message
        assert status_of(r.run_dir)["master"] == mode
        out[mode] = r
    py, co = out["python"], out["compiled"]
    _same_csv(py, co)
    meta = json.loads((co.run_dir / "metrics.json").read_text())
    assert meta["settings"]["source"] == "online (every macro step)"
    for name in ("metrics.csv", "metrics.json"):
        assert (py.run_dir / name).read_bytes() == (co.run_dir / name).read_bytes(), name
    if any(v.startswith("metrics.windows") for v in variant):
        assert meta.get("windows"), "no window rows"


@needs_cc
def test_online_metrics_window_edges_are_read_at_the_same_step():
    """The counters at a window edge are read at the step whose row reaches the edge (the C loop
    returns to Python there): a probe reading a plant state instead gets the same values."""
    from pppauv_cosim.api import setup
    from pppauv_cosim.execution.master import Master
    from pppauv_cosim.results.online_metrics import OnlineMetrics

    class Probe(OnlineMetrics):
        def _read_counts(self):
            s = self.master.slots["f1"]
            return {"x": (self.master.steps_done,
                          s.fmu.getReal([s.inst.fmu.variables["x"].vr])[0])}

    got = {}
    for mode in ("python", "compiled"):
        sysm = setup(SCEN / "formation_native.toml", [
            "simulation.stop=45", f'simulation.master="{mode}"',
            "metrics.windows=[[0.004, 12.345], [12.35, 41.0001], [30.0, 44.995]]"])
        ob = Probe(sysm)
        m = Master(sysm, observers=[ob])
        m.run()
        assert m.loop_kind == mode and ob.ok, (m.loop_note, ob.error)
        got[mode] = (ob.counts_at, ob.window_rows())
    assert got["python"] == got["compiled"]
    steps = sorted(v["x"][0] for k, v in got["compiled"][0].items() if k != "start")
    assert steps == [0, 1234, 1235, 3000, 4100, 4499], steps     # t_k >= edge - h/2


@needs_cc
def test_an_observer_without_a_tap_still_falls_back(tmp_path):
    """A step observer that does not describe its reads (no ``step_tap``) keeps the Python loop."""
    from pppauv_cosim.api import setup
    from pppauv_cosim.execution.master import Master

    class Every:
        n = 0

        def start(self, master):
            pass

        def sample(self, t, row):
            pass

        def progress(self, m):
            pass

        def step(self, t):
            Every.n += 1

        def finish(self, status):
            pass

    m = Master(setup(SCEN / "formation_native.toml", ["simulation.stop=1"]), observers=[Every()])
    m.run()
    assert m.loop_kind == "python" and "called after every macro step" in m.loop_note
    assert Every.n == 100


# ------------------------------------------------------------------------------ fallbacks

@needs_cc
def test_auto_is_the_default_and_python_is_kept(tmp_path):
    r = run_scenario(SCEN / "formation_native.toml", ["simulation.stop=1"],
                     out_dir=tmp_path / "a", postprocess=False, isolate=True)
    assert status_of(r.run_dir)["master"] == "compiled"
    meta = json.loads((r.run_dir / "metadata.json").read_text())
    assert meta["resolved_scenario"]["simulation"]["master"] == "auto"


def test_no_compiler_falls_back_with_one_note(tmp_path, monkeypatch):
    monkeypatch.setattr(cloop, "_LIB", {})
    monkeypatch.setenv("PPPAUV_CC", "no-such-compiler-here")
    notes = []
    r = run_scenario(SCEN / "formation_native.toml", ["simulation.stop=1"],
                     out_dir=tmp_path / "n", postprocess=False, log=notes.append)
    assert r.ok and status_of(r.run_dir)["master"] == "python"
    lines = [n for n in notes if "compiled loop is not available" in n]
    assert len(lines) == 1 and "\n" not in lines[0], notes
    monkeypatch.setattr(cloop, "_LIB", {})


def test_bad_master_value_is_one_line(tmp_path):
    from pppauv_cosim.errors import ScenarioError

    with pytest.raises(ScenarioError) as e:
        run_scenario(SCEN / "formation_native.toml", ['simulation.master="fast"'])
    assert "simulation.master" in str(e.value) and "\n" not in str(e.value)


# ------------------------------------------------------------ the CSV text of the C loop

@needs_cc
def test_fast_repr_is_cpython_repr():
    """cloop.c's own shortest-repr (exact integer arithmetic, 2^-16 <= |x| < 2^50) gives repr(x)
    for every value it formats itself; the rest goes to CPython's PyOS_double_to_string."""
    import ctypes
    import random
    import struct

    lib = cloop.library()
    f = lib.cl_repr
    f.argtypes, f.restype = [ctypes.c_double, ctypes.c_char_p], ctypes.c_int
    buf = ctypes.create_string_buffer(64)
    rng = random.Random(20261217)

    def from_bits(b):
        return struct.unpack("<d", struct.pack("<Q", b))[0]

    values = [0.5, 1.0, 0.1, 0.2, 0.3, 1e-5, 1.5e-5, 1e-4, 9.999999999999999e-05, 1e15,
              1e15 + 1, 2.0 ** 50 - 1, 2.0 ** -16, 123456789012345.67, 60.0, 0.7853981633974483,
              1.5707963267948966, 5e-05, 2.5, 3.0000000000000004, 100.0, 0.001]
    for _ in range(60000):
        e = rng.randint(1023 - 16, 1023 + 49)
        values += [from_bits((e << 52) | rng.getrandbits(52)), from_bits(e << 52),
                   from_bits((e << 52) | 1), from_bits((e << 52) - 1),
                   round(rng.uniform(-1e4, 1e4), rng.randint(0, 12)),
                   float(rng.randint(1, 10 ** 15)), rng.randint(1, 99999) * 10.0 ** rng.randint(-5, 10)]
    done = 0
    for x in values:
        for v in (x, -x):
            k = f(v, buf)
            if k >= 0:
                assert buf.value.decode() == repr(v), (repr(v), buf.value)
                done += 1
    assert done > 0.99 * 2 * len(values) * 0.95
