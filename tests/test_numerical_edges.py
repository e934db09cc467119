"""Numerical edges of SPEC §9 (issue 7 item 4) on the built-in FMUs: δ = 0 with e(0) = 0,
ρ∞ below the floor, θ near θ_max, initial errors of hundreds of metres, zero and huge step sizes.
Each gives a correct run or a named error (setup: one line, exit 2; run: status.json names the
block, the time and how). Runs that may fail go through the worker process."""
import json
import textwrap

import numpy as np
import pytest

from cosim_util import fixture_fmus, loop_toml, write  # noqa: F401
from pppauv_cosim.cli import main
from pppauv_cosim.execution.run import run_scenario
from pppauv_cosim.results.recording import read_timeseries

CURRENT = """
[formation.controller]
current_known = true
nom_current_speed = 0.5
nom_current_direction = 0.5235987755982988
"""
#: SPEC §9 [C]: the rho_inf floor for delta = 0 at h = 0.01 (rounded up)
FLOOR_DELTA0 = {"x": 0.045, "y": 0.0083, "z": 0.0062, "theta": 0.0051, "psi": 0.0103}
#: SPEC §9 [D] at h = 0.05
FLOOR_H005 = {"x": 0.112, "y": 0.021, "z": 0.015, "theta": 0.013, "psi": 0.026}


def scenario(tmp_path, followers=0, stop=10.0, extra=""):
    return write(tmp_path, f"""
        [simulation]
        stop = {stop}
        step = 0.01
        [formation]
        followers = {followers}
        [outputs]
        directory = "{tmp_path / 'runs'}"
        signals = ["*_ctrl.e_*", "*_ctrl.rho_*", "*_ctrl.violations*", "*_ctrl.margin_exits*",
                   "*_ctrl.rearms*", "*.theta",
                   "*_ctrl.tau_*"]
        """ + textwrap.dedent(CURRENT) + textwrap.dedent(extra))


def floor_sets(floor):
    return [f"formation.controller.rho_inf_{c}={v}" for c, v in floor.items()]


def setup_error(capsys, p, overrides, *needles):
    args = ["check", str(p)]
    for o in overrides:
        args += ["--set", o]
    assert main(args) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    # one line naming the file; a value that came from --set is named as that --set
    named = lines[0].startswith(f"error: {p}") if lines else False
    if lines and not named and overrides:
        named = lines[0].startswith("error: --set ") and f"({p})" in lines[0]
    assert len(lines) == 1 and named, err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def finite_rows(run_dir):
    s = read_timeseries(run_dir)
    for k, v in s.items():
        assert np.all(np.isfinite(v)), k
    return s


def status_of(r):
    return json.loads((r.run_dir / "status.json").read_text())


# --- δ = 0 with e(0) = 0 ------------------------------------------------------------------------


@pytest.mark.parametrize("auto_rho0", [True, False])
def test_delta_zero_with_zero_initial_error_falls_back_per_channel(tmp_path, fmus, auto_rho0):
    """The leader starts on its path (e(0) = 0): with δ = 0 the conversion is undefined at
    e = 0 (SPEC §4); P3 uses δ = 1 on those channels and says so; the run is correct."""
    p = scenario(tmp_path, stop=10.0)
    ov = ["formation.controller.delta=0.0", f"formation.controller.auto_rho0={str(auto_rho0).lower()}"]
    warns = []
    r = run_scenario(p, ov + floor_sets(FLOOR_DELTA0), postprocess=False, log=warns.append)
    assert r.ok, r.message
    s = finite_rows(r.run_dir)
    assert s["leader_ctrl.violations"][-1] == 0
    for c in ("x", "y", "z", "psi"):    # e grows from 0 (the vehicle starts at rest), then settles
        e = np.abs(s[f"leader_ctrl.e_{c}"])
        assert e[0] == 0.0 and np.max(e) < 0.2 and e[-1] < 0.01, (c, np.max(e), e[-1])
    log = (r.run_dir / "fmu_messages.log").read_text()
    assert log.count("kind='delta_fallback'") == 4          # x, y, z, psi (theta starts off)
    if not auto_rho0:
        assert any("delta = 0 with e(t0) = 0 on x, y, z, psi" in w for w in warns)


def test_delta_zero_needs_its_own_rho_inf_floor(tmp_path, fmus, capsys):
    p = scenario(tmp_path)
    setup_error(capsys, p, ["formation.controller.delta=0.0"],
                "formation.controller.rho_inf_x: infeasible", "delta = 0", "SPEC §9 P2",
                "auto floor for this step: 0.04472")


# --- ρ∞ below the floor -------------------------------------------------------------------------


def test_rho_inf_below_the_floor_is_a_setup_error(tmp_path, fmus, capsys):
    p = scenario(tmp_path)
    setup_error(capsys, p, ["formation.controller.rho_inf_theta=5e-05"],
                "formation.controller.rho_inf_theta: infeasible: rho_inf[3] (theta) = 5e-05",
                "floor_policy = 'warn'")
    setup_error(capsys, p, ["formation.controller.rho_inf_x=0.0"],
                "formation.controller.rho_inf_x", "'rho_inf > 0'")


def test_rho_inf_below_the_floor_with_floor_policy_warn_runs_and_re_arms(tmp_path, fmus, capsys):
    """SPEC §9 finding 3: the paper's ρ∞ = 5e-5 is left by θ after ~50 s; P4 records the
    violation and re-arms the channel: the run stays finite and counts the event."""
    p = scenario(tmp_path, stop=55.0)
    assert main([str(p), "-q", "--no-postprocess", "--out", str(tmp_path / "r"),
                 "--set", "formation.controller.rho_inf_theta=5e-05",
                 "--set", "formation.controller.floor_policy='warn'"]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and "RuntimeWarning" not in err
    assert all(ln.startswith("warning: ") for ln in err.splitlines() if ln.strip()), err
    assert "rho_inf[3] (theta) = 5e-05 violates" in err
    s = finite_rows(tmp_path / "r")
    # SPEC §12.3: the exit is a strict violation or a margin exit, counted apart, per channel
    assert (s["leader_ctrl.violations_theta"][-1] + s["leader_ctrl.margin_exits_theta"][-1] >= 1
            and s["leader_ctrl.rearms_theta"][-1] >= 1)
    assert s["leader_ctrl.violations"][-1] == s["leader_ctrl.violations_theta"][-1]
    log = (tmp_path / "r" / "fmu_messages.log").read_text()
    assert "kind='violation', channel=3" in log or "kind='margin_exit', channel=3" in log


# --- θ near θ_max -------------------------------------------------------------------------------


def test_theta_near_theta_max_runs(tmp_path, fmus):
    p = scenario(tmp_path, stop=10.0)
    r = run_scenario(p, ["formation.leader.theta0=1.19"], postprocess=False, isolate=True)
    assert r.ok, r.message
    s = finite_rows(r.run_dir)
    assert np.max(np.abs(s["leader.theta"])) < 1.2
    assert abs(s["leader_ctrl.e_theta"][-1]) < 0.05


@pytest.mark.parametrize("ov,needles", [
    (["formation.leader.theta0=1.2"], ("formation.leader.theta0: |theta0| = 1.2 rad is not below "
                                       "theta_max = 1.2",)),
    (["formation.leader.theta0=-1.25"], ("formation.leader.theta0:", "not below theta_max")),
    (["formation.reference.climb=0.1", "formation.controller.theta_max=0.07"],
     ("the reference pitch |theta_d| = 0.2593 rad is not below theta_max = 0.07",)),
])
def test_theta_at_or_beyond_theta_max_is_a_setup_error(tmp_path, fmus, capsys, ov, needles):
    setup_error(capsys, scenario(tmp_path), ov, *needles)


def test_theta_max_reached_during_the_run_is_a_named_failure(tmp_path, fmus):
    """A tight θ_max (0.1 rad) with θ(0) = 0.099: feasible at t0; if the transient reaches θ_max
    the block that detects it is named with the time; otherwise the run stays below it."""
    p = scenario(tmp_path, stop=5.0)
    r = run_scenario(p, ["formation.leader.theta0=0.099", "formation.controller.theta_max=0.1",
                         "formation.plant.theta_max=0.1"], postprocess=False, isolate=True)
    s = finite_rows(r.run_dir)
    if r.ok:
        assert np.max(np.abs(s["leader.theta"])) < 0.1
    else:
        st = status_of(r)
        assert st["instance"] in ("leader", "leader_ctrl") and "theta_max" in st["message"]


# --- initial errors of hundreds of metres -------------------------------------------------------


def test_initial_error_of_a_hundred_metres_converges(tmp_path, fmus):
    p = scenario(tmp_path, followers=1, stop=20.0)
    warns = []
    r = run_scenario(p, ["formation.initial_ranges.x=[160.0, 160.0]"], postprocess=False,
                     isolate=True, log=warns.append)
    assert r.ok, r.message
    s = finite_rows(r.run_dir)
    assert s["f1_ctrl.e_x"][0] > 100
    assert abs(s["f1_ctrl.e_x"][-1]) < 0.01
    assert any("large initial tracking error of 'f1_ctrl' (|e_x(t0)| = 103.5 m)" in w
               for w in warns)


def test_initial_error_of_hundreds_of_metres_is_warned_and_a_named_failure(tmp_path, fmus, capsys):
    p = scenario(tmp_path, followers=1, stop=20.0)
    out = tmp_path / "r"
    rc = main([str(p), "-q", "--no-postprocess", "--out", str(out),
               "--set", "formation.initial_ranges.x=[360.0, 360.0]"])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "warning:" in err and "|e_x(t0)| = 303.5 m" in err
    st = json.loads((out / "status.json").read_text())
    if rc == 0:
        finite_rows(out)
    else:
        assert rc == 1 and st["status"] == "failed"
        assert st["instance"] in ("f1", "f1_ctrl") and st["time"] < 20.0 and st["kind"]
        assert "theta_max" in st["message"] or "non-finite" in st["message"]
        finite_rows(out)                     # everything recorded before the failure is finite


# --- zero and huge step sizes -------------------------------------------------------------------


@pytest.mark.parametrize("ov,needles", [
    (["simulation.step=0.0"], ("simulation.step: must be > 0, got 0.0",)),
    (["simulation.step=-0.01"], ("simulation.step: must be > 0",)),
    (["simulation.step=1.0"], ("formation.controller.rho_inf_x: infeasible", "for h = 1 s",
                               "auto floor for this step: 2.236")),
    (["simulation.step=0.05"], ("formation.controller.rho_inf_x: infeasible", "for h = 0.05 s")),
    (["simulation.step=20.0"], ("simulation.step: 20.0 is longer than the run",)),
    (["simulation.step=1e-9"], ("simulation.step: 1e-09 gives 1e+10 steps (limit 2e+08)",)),
    (["instances.leader_ctrl.rate=10"], ("instances.leader_ctrl.parameters.rho_inf_x: "
                                         "infeasible", "for h = 0.1 s")),
    (["simulation.step=0.2", "formation.controller.observer='ftsmdo_explicit'",
      "formation.controller.floor_policy='off'"],
     ("formation.controller.a1: infeasible: a1*h = 3.0 violates 'a1*h < 2'",)),
])
def test_bad_step_sizes_are_named_setup_errors(tmp_path, fmus, capsys, ov, needles):
    setup_error(capsys, scenario(tmp_path), ov, *needles)


def test_step_0_05_with_its_floor_runs(tmp_path, fmus):
    """SPEC §9 [D] at h = 0.05: feasible with the floor for that step, no violations."""
    p = scenario(tmp_path, stop=20.0)
    r = run_scenario(p, ["simulation.step=0.05", "simulation.output_interval=0.05"]
                     + floor_sets(FLOOR_H005), postprocess=False, isolate=True)
    assert r.ok, r.message
    s = finite_rows(r.run_dir)
    assert s["leader_ctrl.violations"][-1] == 0 and len(s["time"]) == 401


def test_huge_step_one_macro_step_for_the_whole_run(tmp_path, fixture_fmus):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    r = run_scenario(p, ["simulation.stop=1e6", "simulation.step=1e6",
                         "simulation.output_interval=1e6", "instances.ctrl.parameters.k=-1e-6"],
                     postprocess=False)
    assert r.ok and r.steps_done == 1
    s = read_timeseries(r.run_dir)
    assert list(s["time"]) == [0.0, 1e6] and s["plant.x"][-1] == pytest.approx(0.0)


def test_very_many_steps_warn_at_setup(tmp_path, fixture_fmus, capsys):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    assert main(["check", str(p), "-q", "--set", "simulation.stop=1e5",
                 "--set", "simulation.step=0.001"]) == 0
    assert "1e+08 macro steps" in capsys.readouterr().err
