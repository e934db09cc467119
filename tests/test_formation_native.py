"""scenarios/formation_native.toml: the §6.3 formation with all four blocks native (issue 10 item 3).

* the file is scenarios/formation.toml with the four ``[fmus]`` entries replaced by the C twins
  (NativeAuvPlant, NativePPController, NativeFormationReference, NativeOceanDisturbance);
* a 60 s run (``pppauv-cosim run ... --stop 60``, with metrics and plots) gives the timeseries of
  the pythonfmu formation: the same header and rows, the reference and disturbance columns bit
  for bit, every Integer counter equal; not every Real bit for bit, because the native plant's
  M^-1 (Gauss-Jordan in C) has 4 of 25 entries 1 ulp from pppmath's numpy.linalg.inv, so the
  states differ in the last bit from the first step (NativeAuvPlant is specified to 1e-9,
  tests/test_native_plant.py; the controller, reference and disturbance twins are bit-identical
  when swapped alone). Measured on 2026-12-17 over 60 s: max
  |d| / max(|x|, 1) = 1.3e-15 on the plant outputs, 7.1e-13 on the controller outputs
  (leader_ctrl.eps_y, the high-gain loop amplifying the last-bit plant differences). Tolerances
  are those of the host tests (tests/test_hosts.py): 1e-12 for plant, reference and disturbance
  signals, 1e-9 for controller outputs;
* status.json, metrics.csv / metrics.json and the plots: the same files, keys, columns and rows;
  the metrics agree to 1e-9 relative (the model names in metrics.json name the native FMUs);
* the one extra file is fmu_messages.log: the native FMUs log fmi2Instantiate / fmi2FreeInstance
  at fmi2OK (the master instantiates with loggingOn), the pythonfmu FMUs log nothing.

The README's 1500 s run of this scenario is measured, not tested (README, Platforms).
"""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"
STOP = 60
TIGHT_REL = 1e-12     # plant, reference and disturbance outputs
LOOSE_REL = 1e-9      # controller outputs and metrics
NATIVE = {"plant": "NativeAuvPlant", "controller": "NativePPController",
          "reference": "NativeFormationReference", "disturbance": "NativeOceanDisturbance"}
PYTHON = {"plant": "AuvPlant", "controller": "PPController", "reference": "FormationReference",
          "disturbance": "OceanDisturbance"}

pytestmark = pytest.mark.slow


def test_scenario_differs_from_formation_in_the_fmus_entries_only():
    import tomllib
    nat_text = (SCEN / "formation_native.toml").read_text()
    py_text = (SCEN / "formation.toml").read_text()
    assert nat_text.startswith("#") and "pppauv-cosim scenarios/formation_native.toml" in nat_text
    nat, py = tomllib.loads(nat_text), tomllib.loads(py_text)
    assert nat["fmus"] == {k: f"builtin:{v}" for k, v in NATIVE.items()}
    assert py["fmus"] == {k: f"builtin:{v}" for k, v in PYTHON.items()}
    nat.pop("fmus"), py.pop("fmus")
    assert nat == py


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The 60 s runs of formation.toml and formation_native.toml through the CLI (metrics and
    plots included): {"python": run_dir, "native": run_dir}."""
    from pppauv_cosim.fmus.build import ensure_built
    ensure_built(names=list(PYTHON.values()) + list(NATIVE.values()), log=None)
    base = tmp_path_factory.mktemp("formation_native")
    out = {}
    # the pythonfmu blocks hold U_d over each step (pythonfmu has no input derivatives); the
    # native comparison run does the same (input_derivatives = off); "native_auto" is the file as
    # shipped: NativeOceanDisturbance -> NativeAuvPlant with first-order input derivatives
    for tag, scen, extra in (("python", "formation.toml", []),
                             ("native", "formation_native.toml",
                              ["--set", "simulation.input_derivatives=off"]),
                             ("native_auto", "formation_native.toml", [])):
        d = base / tag
        r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", "run", str(SCEN / scen),
                            "--stop", str(STOP), "--out", str(d), "-q", *extra], capture_output=True,
                           text=True, cwd=str(ROOT), timeout=900)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
        out[tag] = d
    return out


def _csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def _num(v: str) -> float:
    return float(v) if v != "" else math.nan


def _rel(a: float, b: float) -> float:
    if a == b or (math.isnan(a) and math.isnan(b)):
        return 0.0
    return abs(a - b) / max(abs(a), 1.0)


def test_timeseries_equals_the_pythonfmu_formation(runs, capsys):
    hp, rp = _csv(runs["python"] / "timeseries.csv")
    hn, rn = _csv(runs["native"] / "timeseries.csv")
    assert hn == hp and len(hn) > 200
    assert len(rn) == len(rp) == STOP * 10 + 1
    ints = set()
    for i, name in enumerate(hp):      # Integer columns: written without a decimal point
        if all(r[i].lstrip("-").isdigit() for r in rp):
            ints.add(i)
    worst = {"plant/reference/disturbance": (0.0, None), "controller": (0.0, None)}
    n_equal = n_vals = 0
    for a, b in zip(rp, rn, strict=True):
        assert a[0] == b[0]                                   # the same sample times
        for i in range(1, len(hp)):
            n_vals += 1
            n_equal += a[i] == b[i]
            if i in ints:
                assert a[i] == b[i], (hp[i], a[0], a[i], b[i])
                continue
            x, y = _num(a[i]), _num(b[i])
            assert math.isnan(x) == math.isnan(y), (hp[i], a[0])
            inst, var = hp[i].split(".", 1)
            if inst.endswith(("_ref", "_dist")):
                assert a[i] == b[i], (hp[i], a[0], a[i], b[i])   # those twins: bit for bit
            g = "controller" if inst.endswith("_ctrl") else "plant/reference/disturbance"
            r = _rel(x, y)
            if r > worst[g][0]:
                worst[g] = (r, f"{hp[i]} at t = {a[0]}")
    with capsys.disabled():
        print(f"\n  formation_native vs formation, {STOP} s, {len(rp)} rows x {len(hp) - 1} "
              f"columns: {n_equal}/{n_vals} values identical; max relative difference "
              + "; ".join(f"{g} {r:.3g} ({w})" for g, (r, w) in worst.items()))
    assert worst["plant/reference/disturbance"][0] <= TIGHT_REL, worst
    assert worst["controller"][0] <= LOOSE_REL, worst


def test_status_metrics_and_plots_have_the_same_shape(runs):
    p, n = runs["python"], runs["native"]
    files_p = sorted(f.name for f in p.iterdir())
    files_n = sorted(f.name for f in n.iterdir())
    assert [f for f in files_n if f != "fmu_messages.log"] == files_p
    assert {"status.json", "metrics.csv", "metrics.json", "timeseries.csv",
            "trajectory_3d.png"} <= set(files_p)
    assert len([f for f in files_p if f.endswith(".png")]) >= 10
    for f in files_p:
        if f.endswith(".png"):
            assert (n / f).stat().st_size > 10_000, f
    if (n / "fmu_messages.log").exists():     # only the native FMUs' instantiate/free lines
        for ln in (n / "fmu_messages.log").read_text().splitlines():
            assert "[OK] fmi2Instantiate" in ln or "[OK] fmi2FreeInstance" in ln, ln

    sp, sn = (json.loads((d / "status.json").read_text()) for d in (p, n))
    assert sorted(sp) == sorted(sn)
    assert sn["status"] == sp["status"] == "ok"
    for k in ("steps_done", "steps_total", "rows", "sim_time", "time", "message"):
        assert sn[k] == sp[k], k

    hp, rp = _csv(p / "metrics.csv")
    hn, rn = _csv(n / "metrics.csv")
    assert hn == hp and len(rn) == len(rp) == 15          # 3 vehicles x 5 channels
    for a, b in zip(rp, rn, strict=True):
        assert a[:2] == b[:2]
        for name, x, y in zip(hp, a, b):
            try:
                fx, fy = float(x), float(y)
            except ValueError:
                assert x == y, name
                continue
            assert _rel(fx, fy) <= LOOSE_REL, (a[:2], name, x, y)

    mp, mn = (json.loads((d / "metrics.json").read_text()) for d in (p, n))

    def walk(a, b, path="metrics.json"):
        assert type(a) is type(b), path
        if isinstance(a, dict):
            assert sorted(a) == sorted(b), path
            for k in a:
                walk(a[k], b[k], f"{path}.{k}")
        elif isinstance(a, list):
            assert len(a) == len(b), path
            for i, (x, y) in enumerate(zip(a, b)):
                walk(x, y, f"{path}[{i}]")
        elif isinstance(a, float):
            assert _rel(a, b) <= LOOSE_REL, (path, a, b)
        elif path.endswith(".model"):
            assert b == "Native" + a, path
        else:
            assert a == b, (path, a, b)

    walk(mp, mn)


def test_shipped_native_formation_uses_input_derivatives(runs):
    """As shipped, the disturbance reaches the native plant as a ramp (SPEC §12.1): metadata names
    the links, and the run stays within the sample-and-hold run's O(h) neighbourhood."""
    meta = json.loads((runs["native_auto"] / "metadata.json").read_text())
    links = meta.get("input_derivatives") or {}
    assert "dist_x" in json.dumps(links)
    hp, rp = _csv(runs["native"] / "timeseries.csv")
    ha, ra = _csv(runs["native_auto"] / "timeseries.csv")
    assert ha == hp and len(ra) == len(rp)
    i = hp.index("f1.x")
    worst = max(abs(float(a[i]) - float(b[i])) for a, b in zip(ra, rp))
    assert 0.0 < worst < 1e-2, worst


def test_setup_checks_apply_to_the_native_controller_too():
    """SPEC §9 feasibility checks (and the floor model) treat NativePPController as the
    PPController it twins: the paper's literal parameters stop at setup with either block."""
    import pytest

    from pppauv_cosim import ScenarioError, setup
    for ctrl in ("builtin:PPController", "builtin:NativePPController"):
        with pytest.raises(ScenarioError, match="rho0|rho_inf|SPEC §9"):
            setup(SCEN / "paper_literal.toml", {"fmus.controller": ctrl})
