"""The x86_64-windows binaries of the FMI 3.0 builds run: tests/fmu_host/fmu3_host.c (a minimal
FMI 3.0 Co-Simulation host in C) cross-compiled with mingw-w64 loads each FMI 3.0 build's DLL
under wine and steps it with fixed inputs; the outputs equal the x86_64-linux .so's under the same
host compiled with gcc (to 1e-9 relative, the tolerance of tests/test_win64.py: the Windows C
runtime's libm), and the Linux host's outputs equal fmpy's FMU3Slave run bit for bit.

Skips (with the reason) without the cross compiler or without a working wine.
"""
from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from pppauv_cosim.fmus import native_build as nb
from test_win64 import REL_TOL, _mingw, _wine_binary, _winpath, rel_diff

HERE = Path(__file__).resolve().parent
HOST_SRC = HERE / "fmu_host" / "fmu3_host.c"
STEPS, H = 2000, 0.01
#: fixed Float64 inputs and parameters per block (name -> value)
SETTINGS = {
    "NativeAuvPlant": {"tau_X": 5.0, "tau_Y": 0.5, "tau_Z": -1.0, "tau_M": 0.05, "tau_N": 0.1,
                       "x0": 60.0, "psi0": 0.5, "current_speed": 0.3,
                       "current_direction": 0.5235987755982988},
    "NativeFormationReference": {"R_f": 7.0, "beta_f": 0.5},
    "NativeOceanDisturbance": {"scale": 1.7},
}


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    cc = _mingw()
    d = tmp_path_factory.mktemp("fmu3_host")
    inc = f"-I{nb.fmi_headers_dir()}"
    flags = ["-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", inc, str(HOST_SRC)]
    subprocess.run(["gcc", *flags, "-o", str(d / "fmu3_host"), "-ldl"], check=True)
    subprocess.run([cc, *flags, "-o", str(d / "fmu3_host.exe"), "-static-libgcc", "-static",
                    "-s"], check=True)
    return d / "fmu3_host", d / "fmu3_host.exe"


@pytest.fixture(scope="module")
def wine(hosts, tmp_path_factory):
    exe = _wine_binary()
    if exe is None:
        pytest.skip("wine is not installed (apt-get install wine64)")
    prefix = tmp_path_factory.mktemp("wineprefix3")
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env.update(WINEPREFIX=str(prefix), WINEDEBUG="-all", WINEDLLOVERRIDES="mscoree,mshtml=")

    def run(args, timeout=300):
        return subprocess.run([exe, str(hosts[1]), *args], capture_output=True, text=True,
                              env=env, timeout=timeout)

    try:
        probe = run([])
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"wine does not run here: {exc}")
    if probe.returncode != 2 or "usage: fmu3_host" not in probe.stderr:
        pytest.skip(f"wine does not run a console program here (exit {probe.returncode})")
    yield run
    subprocess.run([shutil.which("wineserver") or "wineserver", "-k"], env=env,
                   capture_output=True, timeout=60)
    shutil.rmtree(prefix, ignore_errors=True)


def parse(stdout: str) -> dict[int, float]:
    return {int(m.group(1)): float(m.group(2)) for m in
            (re.match(r"^(\d+) = (\S+)\s*$", ln) for ln in stdout.splitlines()) if m}


@pytest.mark.parametrize("name", list(SETTINGS))
def test_fmi3_dll_under_wine_matches_the_so_and_fmpy(hosts, wine, name, tmp_path):
    from pppauv_cosim.fmus.build import ensure_built
    from fmpy.fmi3 import FMU3Slave

    fmu = ensure_built(names=[name + "@3"], log=None, platforms="linux64,win64")[name + "@3"]
    d = tmp_path / "fmu"
    with zipfile.ZipFile(fmu) as z:
        z.extractall(d)
    md = read_model_description(str(fmu))
    var = {v.name: v for v in md.modelVariables}
    ins = [(var[k].valueReference, v) for k, v in SETTINGS[name].items()]
    outs = [v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type == "Float64"]
    args = [md.guid, str(STEPS), repr(H), *[f"{vr}={v!r}" for vr, v in ins], "--",
            *map(str, outs)]
    lin = subprocess.run([str(hosts[0]), str(d / "binaries" / "x86_64-linux" / f"{name}.so"),
                          *args], capture_output=True, text=True, timeout=300)
    assert lin.returncode == 0, lin.stderr
    win = wine([_winpath(d / "binaries" / "x86_64-windows" / f"{name}.dll"), *args])
    assert win.returncode == 0, win.stderr
    assert "# platform = x86_64-windows" in win.stdout and "# platform = x86_64-linux" in lin.stdout
    assert f"# steps = {STEPS}, t = 20" in win.stdout
    a, b = parse(lin.stdout), parse(win.stdout)
    assert sorted(a) == sorted(b) == sorted(outs)
    assert all(math.isfinite(x) for x in a.values())
    worst = max(rel_diff(a[k], b[k]) for k in a)
    assert worst <= REL_TOL, {k: (a[k], b[k]) for k in a if rel_diff(a[k], b[k]) > REL_TOL}
    # the Linux host's run is fmpy's run of the same FMU, bit for bit
    f = FMU3Slave(guid=md.guid, unzipDirectory=str(d), modelIdentifier=name, instanceName="py")
    f.instantiate()
    f.enterInitializationMode(startTime=0.0)
    if ins:
        f.setFloat64([vr for vr, _ in ins], [v for _, v in ins])
    f.exitInitializationMode()
    t = 0.0
    for k in range(STEPS):
        f.doStep(t, H)
        t = (k + 1) * H
    py = dict(zip(outs, f.getFloat64(outs)))
    f.terminate()
    f.freeInstance()
    assert py == a
