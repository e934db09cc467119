"""Swapping blocks for third-party FMUs (issue 4 item 5; README "Interoperability").

* The plant is replaced by a vendor-style plant FMU (tests/fmus/fixture_thirdparty_plant.py):
  inputs ``Fx Fy Fz Mq Mr`` with Fz positive *up*, disturbance inputs ``Ud_*``, no ``x_dot``
  outputs, no units, no InitialUnknowns, no dependency information. The scenario maps the names
  explicitly with ``gain = -1`` on tau_Z -> Fz; the run reproduces the AuvPlant scenario bit for
  bit (the fixture integrates the same equations), and the setup reports what it had to assume.
  The same swapped scenario runs in ecos and libcosim from its SSP export (the gain travels as
  ssc:LinearTransformation).
* The controller is replaced by a controller FMU without any of PPController's optional
  diagnostic outputs (fixture_thirdparty_controller.py): requesting ``e_*``, ``rho_*``,
  ``Ud_hat_*`` is reported as warnings, the run completes.
"""
from __future__ import annotations

import copy
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import host_util as H

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
FIXTURES = {"FixtureThirdPartyPlant": "fixture_thirdparty_plant.py",
            "FixtureThirdPartyController": "fixture_thirdparty_controller.py"}
TAU = {"tau_X": "Fx", "tau_Y": "Fy", "tau_Z": "Fz", "tau_M": "Mq", "tau_N": "Mr"}
CH = ("x", "y", "z", "theta", "psi")
STATE = ("x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r")


@pytest.fixture(scope="module")
def thirdparty(tmp_path_factory):
    """Build the two fixture FMUs (the plant bundles pppmath as package tp_remus_math)."""
    out = tmp_path_factory.mktemp("thirdparty")
    src = tmp_path_factory.mktemp("tp_src")
    shutil.copytree(ROOT / "fmu_src" / "pppmath", src / "tp_remus_math",
                    ignore=shutil.ignore_patterns("__pycache__"))
    paths = {}
    for model, script in FIXTURES.items():
        cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(HERE / "fmus" / script)]
        if model == "FixtureThirdPartyPlant":
            cmd.append(str(src / "tp_remus_math"))
        env = dict(os.environ, PYTHONPATH=str(src))   # the builder imports the script
        res = subprocess.run(cmd + ["-d", str(out)], capture_output=True, text=True, cwd=out,
                             env=env, timeout=120)
        assert res.returncode == 0, res.stdout + res.stderr
        paths[model] = out / f"{model}.fmu"
        assert paths[model].exists()
    return paths


def reference_scenario(runs, stop=10.0):
    sc = copy.deepcopy(H.ONE_AUV)
    sc["simulation"].update(stop=stop, algorithm="gauss-seidel")
    sc["outputs"] = {"directory": str(runs)}
    return sc


def swapped_plant_scenario(runs, plant_fmu, stop=10.0):
    """The one-AUV scenario with the vendor plant: explicit name maps, gain -1 on Fz.
    The plant is declared last: its outputs carry no dependency information, so the loop
    controller <-> plant is cut at the links whose source is declared last (the plant's)."""
    sc = reference_scenario(runs, stop)
    sc["fmus"]["plant"] = str(plant_fmu)
    auv = sc["instances"].pop("auv")
    sc["instances"]["auv"] = auv
    sc["connect_by_name"] = [{"from": "auv_ref", "to": "auv_ctrl"},
                             {"from": "auv", "to": "auv_ctrl"}]
    sc["connections"] = (
        [{"from": f"auv_ctrl.{a}", "to": f"auv.{b}", **({"gain": -1.0} if a == "tau_Z" else {})}
         for a, b in TAU.items()]
        + [{"from": f"auv_dist.dist_{c}", "to": f"auv.Ud_{c}"} for c in CH])
    return sc


def test_third_party_plant_with_name_maps_and_gain_reproduces_ours(thirdparty, tmp_path):
    from pppauv_cosim import run_scenario

    ref = run_scenario(reference_scenario(tmp_path), postprocess=False)
    res = run_scenario(swapped_plant_scenario(tmp_path, thirdparty["FixtureThirdPartyPlant"]),
                       postprocess=False)
    assert ref.ok and res.ok, (ref.message, res.message)
    # the same trajectory, bit for bit: the names and the sign are mapped right
    for n in STATE:
        assert np.array_equal(res.series[f"auv.{n}"], ref.series[f"auv.{n}"]), n
    for n in ("tau_X", "tau_Z", "U_z", "e_x", "rho_psi"):
        assert np.array_equal(res.series[f"auv_ctrl.{n}"], ref.series[f"auv_ctrl.{n}"]), n
    assert "auv.x_dot" not in res.series and "auv.Fz" not in res.series
    # what the setup had to assume is said, not hidden
    text = "\n".join(res.warnings)
    assert "loop" in text and "auv.x -> auv_ctrl.x" in text, text
    assert res.system.cycle_breaks and all(b.startswith("auv.") for b in res.system.cycle_breaks)
    # a wrong sign is visible: without gain = -1 the depth diverges from ours
    bad = swapped_plant_scenario(tmp_path, thirdparty["FixtureThirdPartyPlant"])
    for c in bad["connections"]:
        c.pop("gain", None)
    wrong = run_scenario(bad, postprocess=False)
    z_ref, z_bad = ref.series["auv.z"], wrong.series["auv.z"][:len(ref.series["auv.z"])]
    assert np.max(np.abs(z_bad - z_ref[:len(z_bad)])) > 0.1


@pytest.mark.hosts
def test_swapped_scenario_exports_to_ssp_and_runs_in_ecos_and_libcosim(thirdparty, tmp_path,
                                                                        capsys):
    from pppauv_cosim import run_scenario
    from pppauv_cosim.interop.export_ssp import export_ssp
    from pppauv_cosim.execution.run import setup

    sc = swapped_plant_scenario(tmp_path, thirdparty["FixtureThirdPartyPlant"], stop=5.0)
    sc["simulation"]["algorithm"] = "jacobi"
    ours = run_scenario(sc, postprocess=False)
    assert ours.ok
    ssp = export_ssp(sc, tmp_path / "swapped.ssp")["path"]
    system = setup(sc)
    e = H.run_ecos_ssp(ssp, system)
    c, ex = H.run_cosim_ssp(ssp, system)
    plant = [f"auv.{n}" for n in STATE]
    for host, theirs in (("ecos", e), ("libcosim", c)):
        a, r, w, n = H.compare(ours.series, theirs, plant)
        with capsys.disabled():
            print(f"\n  {host}, swapped plant (gain -1 as ssc:LinearTransformation): plant "
                  f"states rel {r:.3g} ({w}), {n} samples")
        assert n >= 49 and r <= 1e-12, (host, w, r)
    del ex


def test_controller_without_diagnostic_outputs_is_reported_not_fatal(thirdparty, tmp_path):
    from pppauv_cosim import run_scenario

    sc = reference_scenario(tmp_path, stop=5.0)
    sc["fmus"]["controller"] = str(thirdparty["FixtureThirdPartyController"])
    sc["connect_by_name"] = [{"from": "auv_ref", "to": "auv_ctrl"},
                             {"from": "auv", "to": "auv_ctrl"},
                             {"from": "auv_ctrl", "to": "auv"},
                             {"from": "auv_dist", "to": "auv"}]
    wanted = ["auv_ctrl.e_x", "auv_ctrl.rho_x", "auv_ctrl.Ud_hat_x", "auv_ctrl.violations"]
    sc["outputs"]["signals"] = ["auv.*", "auv_ctrl.tau_*"] + wanted
    res = run_scenario(sc)                       # with the metrics/plots post-processing
    assert res.ok, res.message
    for w in wanted:
        assert any(f"requested signal '{w}' does not exist" in m and "not recorded" in m
                   for m in res.warnings), (w, res.warnings)
        assert w not in res.series
    assert np.all(np.isfinite(res.series["auv_ctrl.tau_X"]))
    assert abs(res.series["auv.theta"]).max() < 1.0
    # the vehicle is still recognized (tau_* connections) for the results layer
    assert [v.controller for v in res.system.vehicles] == ["auv_ctrl"]
    status = (res.run_dir / "status.json").read_text()
    assert '"ok"' in status
