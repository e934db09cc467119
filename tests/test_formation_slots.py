"""Formations of any size (issue 11 item 5; SPEC §2; pppauv_cosim.setup.formation_slots).

* The default 'wedge' pattern gives N followers distinct slots; followers 1 and 2 keep the
  paper's slots exactly (the README main job is unchanged); N = 6 converges.
* Per-follower R_f / beta_f / sides lists; coinciding or too-close slots are a setup error (one
  line naming the key), and so is a slot outside the helix radius.
* A third-party-style controller FMU with only the tau outputs runs the formation.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pppauv_cosim.errors import ScenarioError
from pppauv_cosim.fmu_src.pppmath.reference import slot_offset
from pppauv_cosim.setup.formation_slots import pattern_slots
from pppauv_cosim.setup.system import check_scenario

ROOT = Path(__file__).resolve().parents[1]
FORMATION = ROOT / "scenarios" / "formation.toml"
CH = ("x", "y", "z", "theta", "psi")


def _slots(system):
    out = {}
    for v in system.vehicles:
        r = system.instance(v.reference)
        side = r.value("side")
        out[v.name] = slot_offset(r.value("R_f"), r.value("beta_f"), side) if side else (0.0, 0.0)
    return out


def test_pattern_keeps_the_papers_two_slots_bit_for_bit():
    b = math.pi / 4
    assert pattern_slots(5.0, b, [1, -1]) == [(5.0, b, 1), (5.0, b, -1)]
    system = check_scenario(FORMATION)
    for f, s in (("f1", 1), ("f2", -1)):
        r = system.instance(f"{f}_ref")
        assert (r.value("R_f"), r.value("beta_f"), r.value("side")) == (5.0, 0.7853981633974483, s)


@pytest.mark.parametrize("n, pattern", [(6, "wedge"), (13, "wedge"), (64, "wedge"), (6, "v")])
def test_n_followers_get_distinct_slots(n, pattern):
    system = check_scenario(FORMATION, [f"formation.followers={n}",
                                        f'formation.pattern="{pattern}"'])
    slots = _slots(system)
    assert len(slots) == n + 1
    P = np.array(list(slots.values()))
    D = np.hypot(*(P[:, None, :] - P[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(D, np.inf)
    assert D.min() >= 5.0 * math.sin(math.pi / 4) - 1e-9      # R_f sin(beta_f) = 3.54 m
    assert all(a < 0 for name, (a, b) in slots.items() if name != "leader")   # behind the leader
    if n == 6 and pattern == "wedge":
        # rows: f1/f2 row 1 (the paper's slots); f3/f4 extend the V (2 R_f on beta_f); f5/f6 fill row 2
        c = 5.0 * math.cos(math.pi / 4)
        expect = {"f1": (-c, c), "f2": (-c, -c), "f3": (-2 * c, 2 * c), "f4": (-2 * c, -2 * c),
                  "f5": (-2 * c, c), "f6": (-2 * c, -c)}
        for f, (a, b) in expect.items():
            assert slots[f] == pytest.approx((a, b), abs=1e-12), f


def test_per_follower_lists_and_separation_errors():
    system = check_scenario(FORMATION, ["formation.followers=3", "formation.R_f=[5.0, 5.0, 9.0]",
                                        "formation.beta_f=[0.5, 0.5, 0.0]"])
    assert system.instance("f3_ref").value("R_f") == 9.0
    assert _slots(system)["f3"] == pytest.approx((-9.0, 0.0))
    cases = [
        (["formation.followers=3", "formation.R_f=[5.0, 5.0, 5.0]"], "formation.R_f[2]", "coincide"),
        (["formation.followers=2", "formation.sides=[1, 1]", "formation.R_f=[5.0, 6.0]"],
         "formation.R_f[1]", "1 m apart"),
        (["formation.R_f=1.0"], "formation.R_f", "1 m apart"),
        (["formation.followers=30", "formation.R_f=15.0"], "formation.R_f", "helix radius"),
    ]
    for ov, key, text in cases:
        with pytest.raises(ScenarioError) as ei:
            check_scenario(FORMATION, ov)
        msg = str(ei.value)
        assert key + ":" in msg and text in msg and "\n" not in msg, msg
    # the minimum is a setting
    check_scenario(FORMATION, ["formation.R_f=1.0", "formation.min_separation=0.5"])


def test_six_followers_converge_on_distinct_slots(tmp_path):
    from pppauv_cosim import run_scenario

    res = run_scenario(FORMATION, ["formation.followers=6", "simulation.stop=40",
                                   'fmus.plant="builtin:NativeAuvPlant"',
                                   'outputs.signals=["*.x", "*.y", "*_ctrl.e_*"]',
                                   f'outputs.directory="{tmp_path}"'], postprocess=False)
    assert res.ok, res.message
    t = np.asarray(res.series["time"])
    late = t >= 30.0
    pos = {}
    for v in ["leader"] + [f"f{i}" for i in range(1, 7)]:
        for c, tol in zip(CH, (0.05, 0.05, 0.05, 0.02, 0.02)):
            e = np.asarray(res.series[f"{v}_ctrl.e_{c}"])
            assert np.max(np.abs(e[late])) < tol, (v, c, np.max(np.abs(e[late])))
        pos[v] = np.array([res.series[f"{v}.x"][-1], res.series[f"{v}.y"][-1]])
    names = list(pos)
    d = min(np.linalg.norm(pos[a] - pos[b]) for i, a in enumerate(names) for b in names[i + 1:])
    assert d > 3.0, d                     # seven vehicles on seven places, not three


def test_third_party_controller_with_only_tau_outputs_runs_the_formation(tmp_path):
    """tests/fmus/fixture_thirdparty_controller.py: a PD law, outputs tau_* only."""
    import os
    import subprocess
    import sys

    from pppauv_cosim import run_scenario

    out = tmp_path / "fmu"
    out.mkdir()
    res = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                          str(ROOT / "tests" / "fmus" / "fixture_thirdparty_controller.py"),
                          "-d", str(out)], capture_output=True, text=True, cwd=out, timeout=120,
                         env=dict(os.environ))
    assert res.returncode == 0, res.stdout + res.stderr
    fmu = out / "FixtureThirdPartyController.fmu"
    # its own parameters replace PPController's (a PD law: stiffer than the fixture's default
    # so that the pitch holds against the Munk moment in the 0.5 m/s current)
    res = run_scenario(FORMATION, [f'fmus.controller="{fmu}"', "simulation.stop=30",
                                   "formation.controller={kp = 200.0, kd = 150.0}",
                                   'outputs.signals=["*.x", "*.y", "*.z", "*.theta", "*_ctrl.tau_*",'
                                   ' "*_ref.*_d"]',
                                   f'outputs.directory="{tmp_path}"'], postprocess=True)
    assert res.ok, res.message
    assert [v.controller for v in res.system.vehicles] == ["leader_ctrl", "f1_ctrl", "f2_ctrl"]
    for v in ("leader", "f1", "f2"):
        for n in ("tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N"):
            assert np.all(np.isfinite(res.series[f"{v}_ctrl.{n}"]))
        assert np.max(np.abs(res.series[f"{v}.theta"])) < 1.0
        assert np.any(np.abs(res.series[f"{v}_ctrl.tau_X"]) > 0)
        # a PD law without integral action: the formation is held to about a metre
        t = np.asarray(res.series["time"])
        e = np.hypot(np.asarray(res.series[f"{v}.x"]) - np.asarray(res.series[f"{v}_ref.x_d"]),
                     np.asarray(res.series[f"{v}.y"]) - np.asarray(res.series[f"{v}_ref.y_d"]))
        assert np.max(e[t >= 25.0]) < 3.0, (v, np.max(e[t >= 25.0]))
    # the controller has no inverse_model parameter: no inverse-model warning about it
    assert not [w for w in res.warnings if "inverse_model" in w]


@pytest.mark.parametrize("name", ["controller_comparison", "observer_comparison"])
def test_independent_vehicles_on_one_path_are_not_a_formation(name):
    """The comparison studies put one AUV per law/observer on the same leader path on purpose."""
    system = check_scenario(ROOT / "scenarios" / f"{name}.toml")
    refs = [system.instance(v.reference) for v in system.vehicles]
    assert len(refs) >= 4 and all(r.value("side") == 0 for r in refs)
