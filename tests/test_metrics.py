"""Metrics of the results layer: pure functions on synthetic arrays (exact expected values) and
compute_metrics / compute_and_write on a fake series and system."""
from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from pppauv_cosim import defaults

from pppauv_cosim.results import metrics as M
from pppauv_cosim.setup.scenario import VehicleSpec

# ----------------------------------------------------------------------------------------------
# pure functions


def test_settling_time_exact():
    t = np.arange(11.0)
    e = np.array([5, -4, 3, 2, 1, 0.5, 0.005, -0.001, 0.02, 0.001, 0.0])
    assert M.settling_time(t, e, 0.01) == 9.0          # last |e| >= tol at t = 8
    assert M.settling_time(t, e, 0.03) == 6.0
    assert M.settling_time(t, e, 10.0) == 0.0          # always inside: t[0]
    assert M.settling_time(t, e, 0.001) == 10.0        # only the last sample is strictly inside
    assert M.settling_time(t, e, 0.0) == math.inf      # the last sample is not inside: never
    assert M.settling_time(t, -e, 0.01) == 9.0         # |e|
    # the bound is strict: |e| == tol is outside
    assert M.settling_time([0.0, 1.0, 2.0], [0.01, 0.01, 0.0], 0.01) == 2.0
    assert math.isnan(M.settling_time([], [], 0.01))


def test_settling_time_nan_counts_outside():
    t = np.arange(5.0)
    assert M.settling_time(t, [1.0, 0.0, np.nan, 0.0, 0.0], 0.1) == 3.0
    assert M.settling_time(t, [0.0, 0.0, 0.0, 0.0, np.nan], 0.1) == math.inf


def test_settling_time_matches_reference_harness():
    from pppauv_cosim.fmu_src.pppmath.harness import settling_time as harness_st

    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 30.0, 301)
    e = np.exp(-t / 3.0)[:, None] * rng.normal(size=(301, 5))
    ref = harness_st(t, e, 0.01)
    ours = [M.settling_time(t, e[:, i], 0.01) for i in range(5)]
    assert ours == list(ref)


def test_iae_trapezoid_exact():
    assert M.iae([0.0, 1.0, 2.0], [0.0, 2.0, -2.0]) == 3.0     # (0+2)/2 + (2+2)/2
    assert M.iae([0.0, 0.5, 2.0], [1.0, 1.0, 1.0]) == 2.0      # non-uniform steps
    assert M.iae([1.0], [5.0]) == 0.0
    t = np.linspace(0.0, 1.0, 1001)
    assert M.iae(t, 3.0 * t) == pytest.approx(1.5, rel=1e-12)  # linear: trapezoid is exact


def test_max_abs_band_rms_after():
    t = np.arange(6.0)
    x = np.array([9.0, -7.0, 0.5, -0.25, 0.125, -0.5])
    assert M.max_abs(x) == 9.0
    assert M.max_abs_after(t, x, 2.0) == 0.5
    assert M.max_abs_after(t, x, 2.5) == 0.5               # t >= 2.5: -0.25, 0.125, -0.5
    assert math.isnan(M.max_abs_after(t, x, 6.0))
    assert math.isnan(M.max_abs_after(t, x, math.inf))
    assert M.band_after(t, x, 2.0) == (-0.5, 0.5)
    assert M.band_after(t, x, 3.0) == (-0.5, 0.125)
    lo, hi = M.band_after(t, x, 10.0)
    assert math.isnan(lo) and math.isnan(hi)
    assert M.rms_after(t, x, 4.0) == pytest.approx(math.sqrt((0.125 ** 2 + 0.25) / 2), rel=1e-15)


def test_window_start():
    assert M.window_start(0.0, 300.0, 200.0, 0.25) == 200.0
    assert M.window_start(0.0, 1500.0, 200.0, 0.25) == 200.0
    assert M.window_start(0.0, 20.0, 200.0, 0.25) == 15.0     # shorter run: last 25 %
    assert M.window_start(0.0, 200.0, 200.0, 0.25) == 150.0   # ends at start + after
    assert M.window_start(100.0, 140.0, 20.0, 0.5) == 120.0
    assert M.window_start(0.0, 30.0, 20.0, 0.5) == 20.0


def test_wrap_angle():
    a = M.wrap_angle([2 * math.pi + 0.1, math.pi + 0.1, -math.pi - 0.1, 0.3])
    assert a == pytest.approx([0.1, -math.pi + 0.1, math.pi - 0.1, 0.3], abs=1e-12)


def test_shift_back_second_order():
    t = np.arange(0.0, 50.0, 0.1)
    y = np.sin(0.5 * t) + np.cos(0.07 * t)
    s = M.shift_back(t, y, 0.01)
    exact = np.sin(0.5 * (t - 0.01)) + np.cos(0.07 * (t - 0.01))
    # error dt·Δ²·|y'''|/6 = 0.01·0.01·0.125/6 = 2.1e-6 (also at the ends: second-order one-sided)
    assert np.max(np.abs(s - exact)) < 5e-6
    lin = np.interp(t - 0.01, t, y)                           # ½·dt·(Δ−dt)·|y''| = 1.1e-4
    assert np.max(np.abs(lin[1:] - exact[1:])) > 5e-5
    assert np.array_equal(M.shift_back(t, y, 0.0), y)


# ----------------------------------------------------------------------------------------------
# fakes of pppauv_cosim.setup.system objects (only what metrics/plots use)


@dataclass
class FVar:
    name: str


@dataclass
class FFmu:
    variables: dict
    no_feedthrough: set = field(default_factory=set)

    def outputs(self):
        return list(self.variables.values())


@dataclass
class FSetting:
    var: FVar
    value: object


@dataclass
class FInst:
    name: str
    fmu: FFmu
    values: dict = field(default_factory=dict)
    rate: int = 1
    model_name: str = "Fake"

    @property
    def parameters(self):
        return [FSetting(FVar(k), v) for k, v in self.values.items()]

    def value(self, name):
        return self.values.get(name)


@dataclass
class FConn:
    src: str
    src_var: FVar
    dst: str
    dst_var: FVar
    gain: float = 1.0
    offset: float = 0.0

    @property
    def src_ref(self):
        return f"{self.src}.{self.src_var.name}"


@dataclass
class FSim:
    start: float = 0.0
    stop: float = 30.0
    step: float = 0.01
    output_interval: float = 0.1


@dataclass
class FSystem:
    vehicles: list
    instances: dict
    connections: list
    simulation: FSim = field(default_factory=FSim)
    scenario: object = None

    def source_of(self, inst, var):
        for c in self.connections:
            if c.dst == inst and c.dst_var.name == var:
                return c
        return None


CH = M.CHANNELS
TAU = ("tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N")
E0 = {"x": 2.0, "y": -3.0, "z": 1.0, "theta": 0.05, "psi": -1.0}   # e(t) = E0·exp(-t)
UD_OFFSET = 0.002


def _ud(t, i):
    return np.sin(0.5 * t + i) + 0.3 * np.cos(0.07 * t)


def make_fake(names=("a", "b"), laws=("pp_iftsmc", "aftsmc"), current=0.0, current_known=False,
              diagnostics=True, drop=(), T=30.0, dt=0.1, h=0.01):
    """(series, system): vehicles with plant/ref/ctrl/dist, e = E0 exp(-t) per channel, Ud_hat =
    Ud(t - h) - UD_OFFSET, violations 0..3, rearms 0..2, U_x = 1.5 sin, tau_X = 40 cos."""
    t = np.round(np.arange(0.0, T + dt / 2, dt), 10)
    series = {"time": t}
    vehicles, instances, conns = [], {}, []
    state = ("x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r")
    ctrl_out = [*TAU, *(f"{p}_{c}" for p in ("U", "Ud_hat", "e", "rho") for c in CH),
                "violations", "rearms"]
    ctrl_vars = {n: FVar(n) for n in [*state, *(f"{c}_d" for c in CH), "current_known",
                                      "nom_current_speed", "nom_current_direction", "law",
                                      *(ctrl_out if diagnostics else TAU)]}
    for k, (n, law) in enumerate(zip(names, laws)):
        p, r, c, d = n, f"{n}_ref", f"{n}_ctrl", f"{n}_dist"
        vehicles.append(VehicleSpec(name=n, plant=p, controller=c, reference=r, disturbance=d))
        instances[p] = FInst(p, FFmu({s: FVar(s) for s in state}, set(state)),
                             {"current_speed": current, "current_direction": 0.5})
        instances[r] = FInst(r, FFmu({f"{x}_d": FVar(f"{x}_d") for x in CH},
                                     {f"{x}_d" for x in CH}))
        instances[c] = FInst(c, FFmu(ctrl_vars), {"law": law, "current_known": current_known,
                                                  "nom_current_speed": current,
                                                  "nom_current_direction": 0.5})
        instances[d] = FInst(d, FFmu({f"dist_{x}": FVar(f"dist_{x}") for x in CH},
                                     {f"dist_{x}" for x in CH}))
        tc = t - h
        for i, ch in enumerate(CH):
            des = 10.0 * np.sin(0.01 * t + i)
            e = E0[ch] * np.exp(-t)
            series[f"{p}.{ch}"] = des + e
            series[f"{r}.{ch}_d"] = des
            series[f"{d}.dist_{ch}"] = _ud(t, i)
            conns += [FConn(p, FVar(ch), c, FVar(ch)), FConn(r, FVar(f"{ch}_d"), c, FVar(f"{ch}_d")),
                      FConn(c, FVar(TAU[i]), p, FVar(TAU[i])),
                      FConn(d, FVar(f"dist_{ch}"), p, FVar(f"dist_{ch}"))]
            series[f"{c}.{TAU[i]}"] = 40.0 * (i + 1) * np.cos(t)
            if diagnostics:
                series[f"{c}.U_{ch}"] = 1.5 * (i + 1) * np.sin(t)
                series[f"{c}.Ud_hat_{ch}"] = _ud(tc, i) - UD_OFFSET
                series[f"{c}.e_{ch}"] = E0[ch] * np.exp(-tc)
                series[f"{c}.rho_{ch}"] = 2.0 * abs(E0[ch]) * np.exp(-tc) + 0.01
        if diagnostics:
            series[f"{c}.violations"] = np.minimum(np.floor(t / 5.0), 3.0)
            series[f"{c}.rearms"] = np.minimum(np.floor(t / 5.0), 2.0)
    for key in drop:
        series.pop(key)
    return series, FSystem(vehicles, instances, conns, FSim(stop=T, output_interval=dt, step=h))


def _rows(rows, vehicle):
    return {r["channel"]: r for r in rows if r["vehicle"] == vehicle}


def test_compute_metrics_on_fake_exact_values():
    series, system = make_fake()
    rows = M.compute_metrics(series, system)
    assert len(rows) == 10
    assert [r["vehicle"] for r in rows] == ["a"] * 5 + ["b"] * 5
    assert all(set(r) == set(M.COLUMNS) for r in rows)
    a = _rows(rows, "a")
    # |e| = |E0| exp(-t) < 0.01  <=>  t > ln(100 |E0|); the first 0.1 s sample after it
    for ch in CH:
        tol = 0.01
        expect = math.ceil(math.log(abs(E0[ch]) / tol) / 0.1 - 1e-9) / 10
        if abs(E0[ch]) * math.exp(-expect) >= tol:    # exactly on a sample: the next one
            expect += 0.1
        assert a[ch]["settling_time"] == pytest.approx(expect, abs=1e-9), ch
        assert a[ch]["tol"] == 0.01
        assert a[ch]["unit"] == ("rad" if ch in ("theta", "psi") else "m")
        # IAE of E0 exp(-t) on [0, 30] with the trapezoid rule on 0.1 s steps
        t = series["time"]
        expect_iae = np.sum(0.5 * abs(E0[ch]) * (np.exp(-t[1:]) + np.exp(-t[:-1])) * 0.1)
        assert a[ch]["iae"] == pytest.approx(expect_iae, rel=1e-12)
        assert a[ch]["max_abs_e"] == pytest.approx(abs(E0[ch]), rel=1e-12)
        assert a[ch]["after_t"] == 22.5                          # 30 s run: the last 25 %
        assert a[ch]["max_abs_e_after"] == pytest.approx(abs(E0[ch]) * math.exp(-22.5), rel=1e-9)
        st = a[ch]["settling_time"]
        assert a[ch]["max_abs_e_after_settling"] == pytest.approx(abs(E0[ch]) * math.exp(-st),
                                                                  rel=1e-9)
        # the observer residual: Ud(t - h) - Ud_hat = UD_OFFSET, band over t >= 20 s
        assert a[ch]["residual_lo"] == pytest.approx(UD_OFFSET, abs=5e-6)
        assert a[ch]["residual_hi"] == pytest.approx(UD_OFFSET, abs=5e-6)
        assert a[ch]["residual_rms"] == pytest.approx(UD_OFFSET, abs=5e-6)
        assert a[ch]["residual_after_t"] == 20.0                 # 20 s < 30 s run
        assert a[ch]["ud_source"] == "dist_* (no current, nominal model not checked)"
        assert a[ch]["violations"] == 3 and a[ch]["rearms"] == 2
        assert a[ch]["missing"] == ""
        assert a[ch]["max_abs_w"] < 0.5
    assert a["x"]["max_abs_U"] == pytest.approx(1.5 * np.max(np.abs(np.sin(series["time"]))))
    assert a["psi"]["max_abs_tau"] == pytest.approx(200.0)
    assert a["psi"]["tau"] == "tau_N"
    assert a["x"]["error_source"] == "a.x - a_ref.x_d"


def test_settings_change_tolerance_and_windows():
    series, system = make_fake()
    rows = M.compute_metrics(series, system, {"tol_position": 0.5, "metrics.after": 10.0,
                                              "residual_after": 25.0})
    a = _rows(rows, "a")
    assert a["x"]["tol"] == 0.5 and a["theta"]["tol"] == 0.01
    assert a["x"]["settling_time"] == pytest.approx(1.4)            # 2 exp(-t) < 0.5: t > 1.386
    assert a["x"]["after_t"] == 10.0
    assert a["x"]["residual_after_t"] == 25.0


def test_scenario_settings_are_used_and_call_settings_win():
    series, system = make_fake()

    class Sc:
        metrics = {"tol_position": 0.5}
        plots = {}
    system.scenario = Sc()
    assert _rows(M.compute_metrics(series, system), "a")["x"]["tol"] == 0.5
    assert _rows(M.compute_metrics(series, system, {"tol_position": 0.2}), "a")["x"]["tol"] == 0.2


def test_defaults_table_get_param():
    assert defaults.get_param("metrics", "tol_position") == 0.01
    assert defaults.get_param("metrics", "tol_position", 0.3) == 0.3
    assert defaults.get_param("metrics", "tol_position", settings={"tol_position": 0.2}) == 0.2
    assert defaults.get_param("metrics", "tol_position",
                              settings={"metrics.tol_position": 0.4}) == 0.4
    with pytest.raises(KeyError):
        defaults.get_param("metrics", "no_such_thing")
    assert defaults.normalize({"dpi": 50, "tol_angle": 1, "zzz": 2}) == {
        "plots.dpi": 50, "metrics.tol_angle": 1, "zzz": 2}
    assert defaults.check_settings({"tol_angle": 1, "bogus": 2}, "metrics") == ["bogus"]
    defaults.defaults["metrics.tol_angle"] = 0.5
    try:
        assert defaults.get_param("metrics", "tol_angle") == 0.5
    finally:
        defaults.reset_defaults()
    assert defaults.get_param("metrics", "tol_angle") == 0.01


def test_unknown_current_gives_no_residual_band():
    series, system = make_fake(current=0.2, current_known=False)
    rows = M.compute_metrics(series, system)
    for r in rows:
        assert r["residual_lo"] is None and r["residual_hi"] is None
        assert r["ud_source"].startswith("unknown: current 0.2 m/s not known")
    # known to the inverse with the plant's values: the band is back
    series, system = make_fake(current=0.2, current_known=True)
    r = M.compute_metrics(series, system)[0]
    assert r["ud_source"].startswith("dist_* (current known to the inverse")
    assert r["residual_lo"] == pytest.approx(UD_OFFSET, abs=5e-6)
    # known, but a different direction than the plant's
    series, system = make_fake(current=0.2, current_known=True)
    system.instances["a_ctrl"].values["nom_current_direction"] = 1.0
    r = M.compute_metrics(series, system)[0]
    assert r["residual_lo"] is None and "assumes current" in r["ud_source"]


def test_nominal_model_mismatch_gives_no_residual_band():
    series, system = make_fake()
    ctrl = system.instances["a_ctrl"]
    ctrl.fmu = FFmu(dict(ctrl.fmu.variables, nom_m=FVar("nom_m")))
    ctrl.values["nom_m"] = 31.0
    system.instances["a"].values["m"] = 30.48
    rows = _rows(M.compute_metrics(series, system), "a")
    assert rows["x"]["residual_lo"] is None
    assert "nominal model differs" in rows["x"]["ud_source"]
    ctrl.values["nom_m"] = 30.48
    assert _rows(M.compute_metrics(series, system), "a")["x"]["residual_lo"] is not None


def test_missing_signals_are_reported_not_fatal():
    series, system = make_fake(drop=("a_ctrl.Ud_hat_psi", "a_ctrl.rho_z", "a_ctrl.violations"))
    a = _rows(M.compute_metrics(series, system), "a")
    assert a["psi"]["residual_lo"] is None
    assert a["psi"]["ud_source"] == "unknown: no Ud_hat output"
    assert "a_ctrl.Ud_hat_psi" in a["psi"]["missing"]
    assert a["z"]["max_abs_w"] is None and a["z"]["rho_final"] is None
    assert "a_ctrl.rho_z" in a["z"]["missing"]
    assert a["x"]["violations"] is None and "a_ctrl.violations" in a["x"]["missing"]
    assert a["x"]["settling_time"] is not None


def test_third_party_controller_without_diagnostics():
    series, system = make_fake(diagnostics=False)
    rows = M.compute_metrics(series, system)
    a = _rows(rows, "a")
    for ch in CH:
        assert a[ch]["settling_time"] is not None          # from plant and reference
        assert a[ch]["max_abs_tau"] is not None            # the signal feeding the plant
        for k in ("max_abs_U", "residual_lo", "rho_final", "violations"):
            assert a[ch][k] is None
        assert "a_ctrl.U_" + ch in a[ch]["missing"]
    text = M.summary_text(rows, [], system)
    assert "missing signals" in text and "no residual band" in text


def test_error_falls_back_to_controller_output():
    series, system = make_fake(drop=("a.x",))
    a = _rows(M.compute_metrics(series, system), "a")
    assert a["x"]["error_source"] == "a_ctrl.e_x"
    # the controller's samples belong to t - h: settling on its own time base
    assert a["x"]["settling_time"] == pytest.approx(5.4 - 0.01, abs=1e-9)


def test_connection_gain_and_offset_are_applied():
    series, system = make_fake()
    for c in system.connections:
        if c.dst == "a_ctrl" and c.dst_var.name == "x":
            c.gain, c.offset = 2.0, 1.0
    series["a.x"] = (series["a.x"] - 1.0) / 2.0            # what the controller sees is unchanged
    a = _rows(M.compute_metrics(series, system), "a")
    assert a["x"]["max_abs_e"] == pytest.approx(2.0, rel=1e-12)


def test_comparison_rows_only_when_controllers_differ():
    series, system = make_fake()
    rows = M.compute_metrics(series, system)
    assert M.varied_parameters(system) == ["law"]
    comp = M.comparison_rows(rows, system)
    assert [c["vehicle"] for c in comp] == ["a", "b"]
    assert [c["label"] for c in comp] == ["law=pp_iftsmc", "law=aftsmc"]
    assert comp[0]["settling_time_x"] == _rows(rows, "a")["x"]["settling_time"]
    assert comp[1]["residual_hi_psi"] == _rows(rows, "b")["psi"]["residual_hi"]
    series, system = make_fake(laws=("ntsmc", "ntsmc"))
    assert M.comparison_rows(M.compute_metrics(series, system), system) == []
    series, system = make_fake(names=("a",), laws=("ntsmc",))
    assert M.comparison_rows(M.compute_metrics(series, system), system) == []


def test_compute_and_write_files(tmp_path):
    series, system = make_fake()
    text = M.compute_and_write(tmp_path, series, system)
    assert (tmp_path / "summary.txt").read_text() == text
    assert "law=pp_iftsmc" in text and "comparison.csv" in text
    with open(tmp_path / "metrics.csv", newline="") as fh:
        table = list(csv.reader(fh))
    assert tuple(table[0]) == M.COLUMNS
    assert len(table) == 11
    assert table[1][:2] == ["a", "x"]
    with open(tmp_path / "comparison.csv", newline="") as fh:
        comp = list(csv.DictReader(fh))
    assert [c["law"] for c in comp] == ["pp_iftsmc", "aftsmc"]
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["settings"]["tol_position"] == 0.01
    assert doc["varied_parameters"] == ["law"]
    assert len(doc["rows"]) == 10 and len(doc["comparison"]) == 2
    assert doc["vehicles"][0]["violations"] == 3


def test_compute_and_write_never_settling_and_no_comparison(tmp_path):
    series, system = make_fake(names=("a",), laws=("ntsmc",))
    series["a.x"] = series["a.x"] + 1.0                     # constant 1 m error: never settles
    M.compute_and_write(tmp_path, series, system)
    assert not (tmp_path / "comparison.csv").exists()
    with open(tmp_path / "metrics.csv", newline="") as fh:
        row = next(csv.DictReader(fh))
    assert row["settling_time"] == "inf" and row["max_abs_e_after_settling"] == ""
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["rows"][0]["settling_time"] == "inf"          # strict JSON
    assert "never" in (tmp_path / "summary.txt").read_text()


def test_no_vehicles_and_empty_series(tmp_path):
    series, system = make_fake()
    system.vehicles = []
    assert M.compute_metrics(series, system) == []
    assert "no vehicles" in M.compute_and_write(tmp_path, series, system)
    assert M.compute_metrics({"time": np.array([])}, make_fake()[1]) == []


def test_no_disturbance_connected_means_the_start_value():
    series, system = make_fake(names=("a",), laws=("x",))
    system.connections = [c for c in system.connections if not c.dst_var.name.startswith("dist_")]
    series["a_ctrl.Ud_hat_x"] = np.full(series["time"].shape, 0.25)
    a = _rows(M.compute_metrics(series, system), "a")
    assert a["x"]["ud_source"].startswith("constant dist_* start value (no current")
    assert a["x"]["residual_lo"] == a["x"]["residual_hi"] == -0.25
