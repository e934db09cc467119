"""A plant that is not our twin (issue 11; SPEC §12.2; README "Swapping the plant: what to set").

* A third-party-style C plant (tests/fmus/simple_auv_plant.c: diagonal mass, linear damping, no
  Coriolis, no lift, neutrally buoyant, current ignored), compiled here with gcc against fmpy's
  FMI headers, swapped into the one-AUV scenario under the §6.3 disturbances:
  - setup warns that inverse_model = "full" assumes the REMUS 100 model, naming the option;
  - with "full" the loop diverges (the nominal Y_v|v| acts as negative damping);
  - with inverse_model = "inertia" it converges.
* nominal_from_plant copies a plant's own coefficients into nom_*; a plant with other
  coefficients gets a warning naming the option; plant_scale scales coefficient groups.
* Saturation: with tau limits the observer is fed the U the saturated tau produces (SPEC §1),
  so its estimate still tracks the true U_d while tau sits at its limit.
"""
from __future__ import annotations

import copy
import subprocess
import uuid
import zipfile
from pathlib import Path

import numpy as np
import pytest

import host_util as H

HERE = Path(__file__).resolve().parent
CH = ("x", "y", "z", "theta", "psi")
NU = ("u", "v", "w", "q", "r")
PAR = (("m_u", 32.0, "kg"), ("m_v", 62.0, "kg"), ("m_w", 62.0, "kg"), ("I_q", 9.0, "kg.m2"),
       ("I_r", 9.0, "kg.m2"), ("d_u", 8.0, "kg/s"), ("d_v", 60.0, "kg/s"), ("d_w", 60.0, "kg/s"),
       ("d_q", 12.0, "kg.m2/s"), ("d_r", 12.0, "kg.m2/s"), ("c_uu", 2.0, "kg/m"),
       ("BG_W", 6.0, "N.m"), ("max_internal_step", 0.01, "s"), ("theta_max", 1.2, "rad"))


def _model_description(guid: str) -> str:
    rows = []
    vr = 0

    def add(name, causality, start=None, variability="continuous"):
        nonlocal vr
        s = f' start="{start!r}"' if start is not None else ""
        init = ' initial="exact"' if causality == "output" else ""
        rows.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" causality="{causality}" '
                    f'variability="{variability}"{init}><Real{s}/></ScalarVariable>')
        vr += 1

    for n in ("tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N"):
        add(n, "input", 0.0)
    for c in CH:
        add(f"dist_{c}", "input", 0.0)
    add("current_speed", "input", 0.0)
    add("current_direction", "input", 0.0)
    for n in CH + NU:
        add(n, "output")
    for c in CH:
        add(f"{c}_dot", "output")
    for n in CH + NU:
        add(f"{n}0", "parameter", 0.0, "fixed")
    for n, v, _ in PAR:
        add(n, "parameter", v, "fixed")
    outs = "".join(f'      <Unknown index="{i}"/>\n' for i in range(13, 28))
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="SimpleAuvPlant" guid="{guid}"
  generationTool="hand-written test fixture" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="SimpleAuvPlant" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.01"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{outs}    </Outputs>
  </ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture(scope="module")
def simple_plant(tmp_path_factory) -> Path:
    """Compile tests/fmus/simple_auv_plant.c into SimpleAuvPlant.fmu (gcc, fmpy's FMI headers).
    Its outputs declare no dependencies: the master cuts the controller-plant loop at them."""
    import fmpy

    out = tmp_path_factory.mktemp("simple_plant")
    so = out / "SimpleAuvPlant.so"
    inc = Path(fmpy.__file__).parent / "c-code"
    res = subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-std=c99", "-Wall", "-Werror",
                          f"-I{inc}", str(HERE / "fmus" / "simple_auv_plant.c"), "-o", str(so),
                          "-lm"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    fmu = out / "SimpleAuvPlant.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", _model_description("{" + str(uuid.uuid4()) + "}"))
        z.write(so, "binaries/linux64/SimpleAuvPlant.so")
    return fmu


def one_auv(runs, plant="builtin:AuvPlant", stop=10.0, ctrl=None, plant_params=None):
    sc = copy.deepcopy(H.ONE_AUV)
    sc["simulation"].update(stop=stop, algorithm="gauss-seidel")
    sc["fmus"]["plant"] = str(plant)
    sc["instances"]["auv_ctrl"]["parameters"] = dict(ctrl or {})
    sc["instances"]["auv"]["parameters"].update(plant_params or {})
    sc["outputs"] = {"directory": str(runs), "signals": ["auv.*", "auv_ctrl.*", "auv_dist.*"]}
    return sc


def _warnings_about(system, text):
    return [w for w in system.warnings if text in w]


# ---------------------------------------------------------------------------------------------
# the third-party C plant


def test_setup_warns_that_full_inverse_assumes_remus(simple_plant, tmp_path):
    from pppauv_cosim.setup.system import check_scenario

    system = check_scenario(one_auv(tmp_path, simple_plant))
    ws = _warnings_about(system, "inverse_model")
    assert len(ws) == 1, system.warnings
    assert "SimpleAuvPlant" in ws[0] and 'inverse_model = "inertia"' in ws[0]
    assert "instances.auv_ctrl.parameters.inverse_model" in ws[0]
    # with the inertia inverse there is nothing to warn about
    system = check_scenario(one_auv(tmp_path, simple_plant, ctrl={"inverse_model": "inertia"}))
    assert not _warnings_about(system, "inverse_model"), system.warnings
    # nominal_from_plant cannot copy coefficients the plant does not expose (other names)
    sc = one_auv(tmp_path, simple_plant)
    sc["instances"]["auv_ctrl"]["nominal_from_plant"] = True
    from pppauv_cosim.errors import ScenarioError
    with pytest.raises(ScenarioError) as ei:
        check_scenario(sc)
    msg = str(ei.value)
    assert "instances.auv_ctrl.nominal_from_plant" in msg and "exposes none" in msg
    assert "\n" not in msg


def test_full_inverse_diverges_on_the_simple_plant(simple_plant, tmp_path):
    from pppauv_cosim import run_scenario

    res = run_scenario(one_auv(tmp_path, simple_plant, stop=5.0), postprocess=False)
    # the nominal quadratic sway drag acts as negative damping: non-finite or |theta| >= theta_max,
    # or at least a sway speed far beyond anything an AUV does
    if res.ok:
        assert np.nanmax(np.abs(res.series["auv.v"])) > 5.0
    else:
        assert res.status in ("failed",), res.message


def test_inertia_inverse_converges_on_the_simple_plant_under_63_disturbances(simple_plant, tmp_path):
    from pppauv_cosim import run_scenario

    sc = one_auv(tmp_path, simple_plant, stop=40.0, ctrl={"inverse_model": "inertia"})
    res = run_scenario(sc, postprocess=False)
    assert res.ok, res.message
    t = np.asarray(res.series["time"])
    late = t >= 30.0
    for c, tol in zip(CH, (0.05, 0.05, 0.05, 0.02, 0.02)):
        e = np.asarray(res.series[f"auv_ctrl.e_{c}"])
        assert np.all(np.isfinite(e))
        assert np.max(np.abs(e[late])) < tol, (c, np.max(np.abs(e[late])))
    # the disturbances really were the §6.3 ones, and the observer carries the model mismatch:
    # its estimate differs from the injected U_d by the plant's own (unmodelled) dynamics
    d = np.asarray(res.series["auv_dist.dist_y"])
    assert np.max(np.abs(d)) > 1.0
    assert np.max(np.abs(np.asarray(res.series["auv_ctrl.Ud_hat_y"])[late] - d[late])) > 1e-3


# ---------------------------------------------------------------------------------------------
# nominal_from_plant, coefficient warnings, plant_scale


def test_nominal_from_plant_copies_the_plants_coefficients(tmp_path):
    from pppauv_cosim.setup.system import check_scenario

    sc = one_auv(tmp_path, plant_params={"W": 450.0, "Y_vv": -600.0})
    system = check_scenario(sc)
    ws = _warnings_about(system, "differ from the plant's own coefficients")
    assert len(ws) == 1 and "W 299 vs 450" in ws[0] and "Y_vv -1310 vs -600" in ws[0], ws
    assert "instances.auv_ctrl.nominal_from_plant = true" in ws[0]
    sc["instances"]["auv_ctrl"]["nominal_from_plant"] = True
    system = check_scenario(sc)
    assert not _warnings_about(system, "differ from"), system.warnings
    ctrl = system.instance("auv_ctrl")
    assert ctrl.value("nom_W") == 450.0 and ctrl.value("nom_Y_vv") == -600.0
    assert ctrl.value("nom_B") == 308.0
    assert "nominal_from_plant (from auv.W)" in ctrl.setting_key("nom_W")
    # both at once is ambiguous
    sc["instances"]["auv_ctrl"]["parameters"] = {"nom_W": 300.0}
    from pppauv_cosim.errors import ScenarioError
    with pytest.raises(ScenarioError, match="remove one of the two"):
        check_scenario(sc)


def test_plant_scale_scales_groups_and_formation_options(tmp_path):
    from pppauv_cosim.errors import ScenarioError
    from pppauv_cosim.setup.plant_match import GROUPS
    from pppauv_cosim.setup.system import check_scenario

    sc = one_auv(tmp_path)
    sc["instances"]["auv"]["plant_scale"] = {"mass": 2.0, "damping": 0.0}
    system = check_scenario(sc)
    p = system.instance("auv")
    assert p.value("W") == 598.0 and p.value("Iz") == 6.9 and p.value("Y_vv") == 0.0
    assert p.value("Y_uv") == -28.6                       # lift untouched
    assert all(p.value(n) == 0.0 for n in GROUPS["damping"])
    assert _warnings_about(system, "differ from the plant's own coefficients")
    sc["instances"]["auv"]["plant_scale"] = {"dampnig": 0.5}
    with pytest.raises(ScenarioError, match="did you mean 'damping'"):
        check_scenario(sc)
    # the [formation] forms reach every vehicle
    root = Path(__file__).resolve().parents[1]
    system = check_scenario(root / "scenarios" / "formation.toml",
                            ["formation.plant_scale={lift = 0.5}", "formation.nominal_from_plant=true"])
    for v in ("leader", "f1", "f2"):
        assert system.instance(v).value("N_ur") == -1.0
        assert system.instance(f"{v}_ctrl").value("nom_N_ur") == -1.0
    assert not _warnings_about(system, "differ from"), system.warnings


# ---------------------------------------------------------------------------------------------
# saturation: the observer sees the tau that saturation produces


def test_observer_tracks_true_disturbance_while_tau_saturates(tmp_path):
    from pppauv_cosim import run_scenario

    lim = {"tau_X_max": 60.0, "tau_Y_max": 400.0, "tau_Z_max": 150.0, "tau_M_max": 25.0,
           "tau_N_max": 20.0}
    sc = one_auv(tmp_path, stop=8.0, ctrl=dict(lim, current_known=True, nom_current_speed=0.2,
                                                nom_current_direction=0.5235987755982988),
                 plant_params=lim)
    sc["simulation"]["output_interval"] = 0.01
    res = run_scenario(sc, postprocess=False)
    assert res.ok, res.message
    t = np.asarray(res.series["time"])
    sat = np.zeros(t.shape, bool)
    for n, v in lim.items():
        sat |= np.abs(np.asarray(res.series[f"auv_ctrl.{n[:-4]}"])) >= v * (1 - 1e-12)
    window = sat & (t >= 1.0)            # saturated samples after the observer's transient
    assert window.sum() >= 5, "the limits never bind: the test would prove nothing"
    for c in CH:
        U = np.asarray(res.series[f"auv_ctrl.U_{c}"])
        err = np.abs(np.asarray(res.series[f"auv_ctrl.Ud_hat_{c}"])
                     - np.asarray(res.series[f"auv_dist.dist_{c}"]))
        assert np.max(err[window]) < 0.1, (c, np.max(err[window]))
    # ... while the law's U is not what the vehicle got: eta_ddot - U_d (finite differences of
    # the recorded eta_dot, h = 0.01) differs from U by far more than the observer's error
    h = 0.01
    gap = 0.0
    for c in ("x", "y"):
        acc = np.diff(np.asarray(res.series[f"auv.{c}_dot"])) / h
        U = np.asarray(res.series[f"auv_ctrl.U_{c}"])[:-1]
        d = np.asarray(res.series[f"auv_dist.dist_{c}"])[:-1]
        gap = max(gap, float(np.max(np.abs(acc - d - U)[window[:-1]])))
    assert gap > 0.5, gap
