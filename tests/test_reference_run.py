"""Results cannot change silently (issue 5 item 3): a short formation run against a recorded
reference.

``tests/data/reference_formation_5s.csv`` holds every output of scenarios/formation.toml (leader +
2 followers, §6.3 disturbances, 0.5 m/s current) over 5 s simulated, decimated to one row per
0.5 s, floats in full precision (repr); ``reference_formation_5s.json`` says where and with what
it was recorded. It was recorded before the speed-ups of issue 5, so the optimized FMUs must
reproduce the unoptimized arithmetic bit for bit.

* on the platform of the recording (same machine type, C library and Python minor version --
  ``math.sin`` & co. come from the C library) the run must be **bit-identical**;
* elsewhere it must agree to 1e-9 relative (different libm rounding is allowed, nothing else).

The columns of the recording are compared; a run may have more (outputs added later).

The direct in-process loop of ``benchmarks/direct.py`` (the benchmark's floor, the same math
without FMI) is checked against the same reference, so the floor stays the same algorithm.

Re-record only on purpose (a deliberate change of the results), and say so in the commit::

    python tests/test_reference_run.py --record
"""
from __future__ import annotations

import csv
import json
import platform
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
CSV = DATA / "reference_formation_5s.csv"
META = DATA / "reference_formation_5s.json"
SCENARIO = ROOT / "scenarios" / "formation.toml"
OVERRIDES = ["simulation.stop=5", "simulation.output_interval=0.5"]
RTOL = 1e-9


def _platform_key() -> dict:
    return {"machine": platform.machine(), "libc": " ".join(platform.libc_ver()),
            "python": ".".join(platform.python_version_tuple()[:2]), "system": platform.system()}


def _run(out_dir: Path) -> tuple[dict, object]:
    from pppauv_cosim import run_scenario

    res = run_scenario(SCENARIO, overrides=OVERRIDES, out_dir=out_dir, postprocess=False)
    assert res.status == "ok", res.message
    return res.series, res.system


def _read_reference() -> dict:
    with open(CSV, encoding="utf-8", newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    arr = np.array([[float(x) for x in r] for r in body], dtype=np.float64)
    return {name: arr[:, j] for j, name in enumerate(header)}


def _compare(got: dict, ref: dict, bitwise: bool) -> None:
    # every recorded signal must still exist; signals added since the recording (e.g. the
    # per-channel envelope counters of SPEC §12.3) are not compared: the common columns are
    lost = sorted(set(ref) - set(got))
    assert not lost, f"recorded signals missing from the run: {lost}"
    worst = (0.0, None)
    for name, r in ref.items():
        g = np.asarray(got[name], dtype=np.float64)
        assert g.shape == r.shape, (name, g.shape, r.shape)
        if bitwise:
            same = np.array_equal(g.view(np.uint64), r.view(np.uint64))
            if not same:
                i = int(np.argmax(g != r))
                raise AssertionError(
                    f"{name} differs from the reference at t = {ref['time'][i]}: {g[i]!r} != "
                    f"{r[i]!r} (bit-identical results expected on the recording platform)")
        else:
            scale = max(1.0, float(np.max(np.abs(r))))
            d = float(np.max(np.abs(g - r))) / scale
            if d > worst[0]:
                worst = (d, name)
    assert worst[0] <= RTOL, f"{worst[1]} differs from the reference by {worst[0]:.3g} (relative)"


@pytest.fixture(scope="module")
def reference():
    if not CSV.exists():
        pytest.fail(f"{CSV} missing: record it with `python {Path(__file__).name} --record`")
    meta = json.loads(META.read_text())
    return _read_reference(), meta


@pytest.fixture(scope="module")
def cosim_run(fmus, tmp_path_factory, reference):
    return _run(tmp_path_factory.mktemp("refrun") / "run")


def test_formation_run_matches_the_recorded_reference(cosim_run, reference):
    series, _ = cosim_run
    ref, meta = reference
    _compare(series, ref, bitwise=False)


def test_formation_run_is_bit_identical_on_the_recording_platform(cosim_run, reference):
    ref, meta = reference
    if meta.get("platform") != _platform_key():
        pytest.skip(f"recorded on {meta.get('platform')}, this is {_platform_key()}: only the "
                    f"{RTOL:g} comparison applies")
    series, _ = cosim_run
    _compare(series, ref, bitwise=True)


def test_direct_math_loop_reproduces_the_reference(cosim_run, reference):
    """benchmarks/direct.py (no FMI) computes the same plant states and tau."""
    from benchmarks.direct import DirectLoop

    _, system = cosim_run
    ref, meta = reference
    _, rec = DirectLoop(system).run()
    bitwise = meta.get("platform") == _platform_key()
    for name, vals in rec.items():
        g = np.asarray(vals, dtype=np.float64)
        r = ref[name]
        assert g.shape == r.shape, name
        if bitwise:
            assert np.array_equal(g, r), (name, float(np.max(np.abs(g - r))))
        else:
            assert np.max(np.abs(g - r)) <= RTOL * max(1.0, float(np.max(np.abs(r)))), name


def _record() -> None:
    import tempfile

    sys.path.insert(0, str(ROOT))
    from pppauv_cosim.fmus.build import ensure_built

    ensure_built(log=None)
    with tempfile.TemporaryDirectory() as d:
        series, system = _run(Path(d) / "run")
    names = ["time"] + list(system.signal_names)
    DATA.mkdir(parents=True, exist_ok=True)
    n = len(series["time"])
    with open(CSV, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(names) + "\n")
        for i in range(n):
            fh.write(",".join(repr(float(series[k][i])) for k in names) + "\n")
    import fmpy
    import pythonfmu

    META.write_text(json.dumps({
        "scenario": "scenarios/formation.toml", "overrides": OVERRIDES,
        "rows": n, "columns": len(names), "platform": _platform_key(),
        "python": sys.version.split()[0], "numpy": np.__version__, "fmpy": fmpy.__version__,
        "pythonfmu": pythonfmu.__version__,
    }, indent=1) + "\n")
    print(f"wrote {CSV} ({n} rows x {len(names)} columns) and {META}")


if __name__ == "__main__":
    if "--record" in sys.argv:
        _record()
    else:
        print(__doc__)
