"""win64 binaries of the native FMUs (issue 16): cross-compiled with mingw-w64, checked, run.

* ``pppauv-cosim build`` puts ``binaries/win64/<Model>.dll`` beside the linux64 .so of every native
  FMU (NativeAuvPlant, NativePPController, NativeFormationReference, NativeOceanDisturbance) when
  the mingw-w64 cross compiler is there (``--platforms``; default: every platform whose compiler
  is found), one modelDescription for both; the stamp records the platform set; rebuilds are
  byte-identical;
* each DLL: PE32+ x86-64, the 34 FMI 2.0 co-simulation functions exported under their standard
  names (the list is checked against fmpy's fmi2Functions.h), only Windows system DLLs imported
  (no libgcc_s / libwinpthread), ``fmpy validate`` and ``platforms.check_fmu`` clean -- read
  with pefile and with objdump; the checks catch broken DLLs;
* under wine: tests/fmu_host/fmu_host.c cross-compiled with mingw loads the DLLs and prints the
  final state with %.17g; the same host compiled with gcc runs the linux64 .so files; they agree
  to 1e-9 relative: 100 s of the plant alone with constant tau, two connected plants, and 100 s
  of the all-native one-AUV closed loop (NativeAuvPlant + NativePPController +
  NativeFormationReference + NativeOceanDisturbance, h = 0.01, the System of
  tests/host_util.ONE_AUV; command line by tests/c_host.py).

Skips (with the reason) without the cross compiler or without a working wine.
"""
from __future__ import annotations

import json
import math
import os
import re
import shutil
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from pppauv_cosim.fmus import native_build as nb
from pppauv_cosim.fmus import platforms as P

ROOT = Path(__file__).resolve().parents[1]
BOTH = "linux64,win64"
HOST_SRC = ROOT / "tests" / "fmu_host" / "fmu_host.c"
REL_TOL = 1e-9
DLL = "binaries/win64/NativeAuvPlant.dll"
SO = "binaries/linux64/NativeAuvPlant.so"
#: the four blocks of a vehicle (the closed loop under wine below)
VEHICLE = ("NativeAuvPlant", "NativePPController", "NativeFormationReference",
           "NativeOceanDisturbance")
NATIVE = VEHICLE + ("NativeAcousticLink", "NativeFollowerReference")
#: 100 s of the plant (h = 0.01) with constant tau; tau_X saturates at tau_X_max
PLANT_RUN = ["-n", "10000", "-h", "0.01",
             "-s", "plant.tau_X=5", "-s", "plant.tau_Y=0.5", "-s", "plant.tau_Z=-1",
             "-s", "plant.tau_M=0.05", "-s", "plant.tau_N=0.1", "-s", "plant.x0=60",
             "-s", "plant.psi0=0.5", "-s", "plant.tau_X_max=4",
             "-s", "plant.current_speed=0.3", "-s", "plant.current_direction=0.5235987755982988"]


def _mingw() -> str:
    cc = P.find_compiler("win64")
    if cc is None:
        pytest.skip("no mingw-w64 cross compiler (apt-get install gcc-mingw-w64-x86-64): "
                    "the native FMUs are built for linux64 only here")
    return cc


@pytest.fixture(scope="session")
def dual():
    """build/NativeAuvPlant.fmu for linux64 and win64 (win64 is built when asked for)."""
    _mingw()
    from pppauv_cosim.fmus.build import build_dir
    fmu = nb.build_native_plant(build_dir() / "NativeAuvPlant.fmu", log=None, platforms=BOTH)
    assert P.fmu_platforms(fmu) == ["linux64", "win64"]
    return fmu


@pytest.fixture(scope="session")
def duals():
    """build/<Model>.fmu of every native FMU for linux64 and win64."""
    _mingw()
    from pppauv_cosim.fmus.build import build_dir
    out = {n: nb.build_native(n, build_dir() / f"{n}.fmu", log=None, platforms=BOTH)
           for n in NATIVE}
    for fmu in out.values():
        assert P.fmu_platforms(fmu) == ["linux64", "win64"]
    return out


@pytest.fixture(scope="session")
def dll(dual, tmp_path_factory):
    d = tmp_path_factory.mktemp("dll")
    with zipfile.ZipFile(dual) as z:
        return Path(z.extract(DLL, d))


@pytest.fixture(scope="session")
def dlls(duals, tmp_path_factory):
    d = tmp_path_factory.mktemp("dlls")
    out = {}
    for n, fmu in duals.items():
        with zipfile.ZipFile(fmu) as z:
            out[n] = Path(z.extract(f"binaries/win64/{n}.dll", d))
    return out


# ------------------------------------------------------------------------------------ build

@pytest.mark.parametrize("name", NATIVE)
def test_build_adds_the_win64_dll_beside_the_so(duals, name):
    fmu = duals[name]
    so, dll = f"binaries/linux64/{name}.so", f"binaries/win64/{name}.dll"
    with zipfile.ZipFile(fmu) as z:
        names = z.namelist()
        stamp = json.loads(z.read(nb.STAMP))
        md = z.read("modelDescription.xml").decode()
    assert {so, dll} <= set(names)
    assert [n for n in names if n.startswith("binaries/")] == [so, dll]
    assert names.count("modelDescription.xml") == 1 and f'modelIdentifier="{name}"' in md
    assert stamp["platforms"] == ["linux64", "win64"]
    assert stamp["source_sha256"] == nb.source_hash(name)
    assert "-static-libgcc" in stamp["toolchains"]["win64"]["flags"]
    assert "mingw" in stamp["toolchains"]["win64"]["compiler"].lower()
    assert not nb.is_stale(name, fmu) and nb.is_stale(name, fmu, platforms="linux64")


def test_stamp_includes_the_platform_set_and_rebuilds_are_identical(tmp_path):
    _mingw()
    fmu = tmp_path / "NativeAuvPlant.fmu"
    logs = []
    nb.build_native_plant(fmu, log=logs.append, platforms="linux64")
    assert P.fmu_platforms(fmu) == ["linux64"]
    # the default is this machine's platform: the linux64-only FMU serves it
    assert not nb.is_native_stale(fmu) and not nb.is_native_stale(fmu, "linux64")
    assert nb.is_native_stale(fmu, BOTH)
    nb.build_native_plant(fmu, log=logs.append, platforms=BOTH)     # win64 when asked for
    assert P.fmu_platforms(fmu) == ["linux64", "win64"] and "linux64, win64" in logs[-1]
    first = zipfile.ZipFile(fmu).read(DLL)
    nb.build_native_plant(fmu, log=logs.append)             # the default: linux64 is in it
    assert logs[-1].endswith("is up to date") and P.fmu_platforms(fmu) == ["linux64", "win64"]
    nb.build_native_plant(fmu, log=logs.append, force=True, platforms=["win64", "linux64"])
    assert zipfile.ZipFile(fmu).read(DLL) == first       # no time stamp, fixed image base
    nb.build_native_plant(fmu, log=logs.append, platforms="win64")   # a Windows-only FMU
    assert P.fmu_platforms(fmu) == ["win64"]


def test_cli_build_platforms_option_says_which_platforms(tmp_path, monkeypatch, capsys):
    _mingw()
    from pppauv_cosim.cli import main
    assert main(["build", "--out", str(tmp_path), "--platforms", "linux64,win64", "NativeAuvPlant"]) == 0
    out = capsys.readouterr().out
    assert f"NativeAuvPlant: {tmp_path / 'NativeAuvPlant.fmu'} (linux64, win64)" in out
    assert main(["build", "--out", str(tmp_path), "--platforms", "linux64,win99", "NativeAuvPlant"]) == 1
    assert "unknown platform 'win99'" in capsys.readouterr().err


def test_default_platforms_follow_the_compilers_found(monkeypatch, tmp_path):
    monkeypatch.setenv("PPPAUV_CC_WIN64", "no-such-mingw-pppauv")
    assert P.resolve() == ["linux64"]
    monkeypatch.delenv("PPPAUV_CC_WIN64")
    assert P.resolve() == ["linux64"]              # win64 only when named, compiler or not
    monkeypatch.setenv("PPPAUV_CC_WIN64", "no-such-mingw-pppauv")
    assert P.resolve("win64,linux64") == ["linux64", "win64"]
    with pytest.raises(nb.NativeBuildError, match="no-such-mingw-pppauv.*win64 not found on PATH"
                                                 ".*gcc-mingw-w64-x86-64"):
        nb.build_native_plant(tmp_path / "x.fmu", log=None, platforms="linux64,win64")
    assert not (tmp_path / "x.fmu").exists()


# ------------------------------------------------------------------------------------ checks

def _header_functions():
    text = (nb.fmi_headers_dir() / "fmi2Functions.h").read_text()
    names = re.findall(r"FMI2_Export\s+\w+TYPE\s+(fmi2\w+)\s*;", text)
    me_part = text[text.rindex("for Model Exchange"):text.rindex("for Co-Simulation")]
    me = set(re.findall(r"FMI2_Export\s+\w+TYPE\s+(fmi2\w+)\s*;", me_part))
    return [n for n in names if n not in me], me


def test_the_fmi2_function_list_is_the_standard_header():
    cs, me = _header_functions()
    assert cs == list(P.FMI2_CS_FUNCTIONS) and len(cs) == 34 and len(me) == 10


@pytest.mark.parametrize("name", NATIVE)
@pytest.mark.parametrize("reader", ["pefile", "objdump"])
def test_dll_is_pe32plus_x64_exports_fmi2_imports_only_system_dlls(dlls, name, reader):
    dll = dlls[name]
    if reader == "pefile":
        pytest.importorskip("pefile", reason="pefile is not installed (pip install pefile)")
    elif P._objdump() is None:
        pytest.skip("no objdump")
    info = P.pe_info(dll, reader)
    assert info.machine == 0x8664 and info.magic == 0x20B and info.characteristics & 0x2000
    assert sorted(info.exports) == sorted(P.FMI2_CS_FUNCTIONS)    # 34, nothing else
    assert {d.lower() for d in info.imports} == {"kernel32.dll", "msvcrt.dll"}
    assert P.check_pe_dll(dll, reader=reader) == []
    print(f"\n{reader}: {dll.name} {dll.stat().st_size} bytes, {len(info.exports)} exports, "
          f"imports {', '.join(info.imports)}")


@pytest.mark.parametrize("name", NATIVE)
def test_fmu_with_both_binaries_is_clean(duals, name):
    from fmpy.validation import validate_fmu
    dual = duals[name]
    assert validate_fmu(str(dual)) == []
    assert P.check_fmu(dual) == []
    cli = Path(sys.executable).parent / "fmpy"           # the `fmpy validate` command too
    if cli.is_file():
        r = subprocess.run([str(cli), "validate", str(dual)], capture_output=True, text=True)
        assert r.returncode == 0, r.stdout + r.stderr


def _patched(src: Path, dst: Path, offset_from_pe: int, fmt: str, value: int) -> Path:
    data = bytearray(src.read_bytes())
    pe = struct.unpack_from("<I", data, 0x3C)[0]
    struct.pack_into(fmt, data, pe + offset_from_pe, value)
    dst.write_bytes(bytes(data))
    return dst


@pytest.mark.parametrize("reader", ["pefile", "objdump"])
def test_checks_catch_broken_dlls(dll, tmp_path, reader):
    if reader == "pefile":
        pytest.importorskip("pefile")
    # a DLL that needs the MinGW runtime (libgcc_s_seh-1.dll for 128-bit division) and exports
    # only one FMI function
    src = tmp_path / "bad.c"
    src.write_text("__declspec(dllexport) unsigned __int128 fmi2DoStep(unsigned __int128 a,"
                   " unsigned __int128 b) { return a / b; }\n")
    bad = tmp_path / "bad.dll"
    subprocess.run([_mingw(), "-shared", "-O2", "-shared-libgcc", str(src), "-o", str(bad)],
                   check=True, capture_output=True)
    probs = P.check_pe_dll(bad, reader=reader)
    assert any("MinGW runtime DLL libgcc_s_seh-1.dll" in p for p in probs), probs
    assert any("33 FMI 2.0 functions not exported" in p and "fmi2Instantiate" in p
               for p in probs), probs
    # 32-bit machine field, PE32 magic (patched copies of the good DLL)
    m = _patched(dll, tmp_path / "i386.dll", 4, "<H", 0x14C)
    assert P.check_pe_dll(m, reader=reader) != []
    g = _patched(dll, tmp_path / "pe32.dll", 24, "<H", 0x10B)
    if reader == "pefile":
        assert any("not PE32+" in p for p in P.check_pe_dll(g, reader=reader))
    # not a PE file at all: an ELF executable
    so = tmp_path / "x.so"
    shutil.copy(shutil.which("true"), so)
    assert "cannot read it as a Windows DLL" in P.check_pe_dll(so, reader=reader)[0]
    assert P.check_binary(so, "linux64") == []      # an x86-64 ELF (PIE is ET_DYN)
    assert "not an ELF file" in P.check_binary(dll, "linux64")[0]


def test_check_fmu_names_a_missing_or_foreign_binary(dual, tmp_path):
    broken = tmp_path / "broken.fmu"
    with zipfile.ZipFile(dual) as zin, zipfile.ZipFile(broken, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == DLL:
                data = zin.read(SO)          # an ELF file where the DLL should be
            zout.writestr(info, data)
    probs = P.check_fmu(broken, validate=False)
    assert len(probs) == 1 and DLL in probs[0] and "cannot read it as a Windows DLL" in probs[0]
    assert P.check_fmu(dual, platforms=["darwin64"], validate=False) == [
        f"{dual.name}: binaries/darwin64/NativeAuvPlant.dylib is missing"]


# ------------------------------------------------------------------------------------ wine

def _wine_binary() -> str | None:
    for cand in ("wine64", "wine", "/usr/lib/wine/wine64"):
        path = shutil.which(cand) or (cand if os.path.isfile(cand) else None)
        if path:
            return path
    return None


@pytest.fixture(scope="session")
def hosts(tmp_path_factory):
    """fmu_host compiled with gcc (linux64) and with mingw-w64 (win64)."""
    cc = _mingw()
    d = tmp_path_factory.mktemp("fmu_host")
    inc = f"-I{nb.fmi_headers_dir()}"
    flags = ["-O2", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", inc, str(HOST_SRC)]
    subprocess.run(["gcc", *flags, "-o", str(d / "fmu_host"), "-ldl"], check=True)
    subprocess.run([cc, *flags, "-o", str(d / "fmu_host.exe"), "-static-libgcc", "-static", "-s"],
                   check=True)
    return d / "fmu_host", d / "fmu_host.exe"


@pytest.fixture(scope="session")
def wine(hosts, tmp_path_factory):
    """A headless wine in a fresh WINEPREFIX: run(args) -> CompletedProcess (stdout text)."""
    exe = _wine_binary()
    if exe is None:
        pytest.skip("wine is not installed (apt-get install wine64): the win64 DLL is checked "
                    "statically only")
    prefix = tmp_path_factory.mktemp("wineprefix")
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env.update(WINEPREFIX=str(prefix), WINEDEBUG="-all", WINEDLLOVERRIDES="mscoree,mshtml=")

    def run(args, timeout=300):
        return subprocess.run([exe, str(hosts[1]), *args], capture_output=True, text=True,
                              env=env, timeout=timeout)

    t0 = time.perf_counter()
    try:
        probe = run([])        # usage error: exit 2 -- proves wine starts a console program
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"wine does not run here: {exc}")
    if probe.returncode != 2 or "usage: fmu_host" not in probe.stderr:
        tail = " ".join(probe.stderr.split()[-30:])
        pytest.skip(f"wine does not run a console program here (exit {probe.returncode}): {tail}")
    run.first_start = time.perf_counter() - t0
    yield run
    subprocess.run([shutil.which("wineserver") or "wineserver", "-k"], env=env,
                   capture_output=True, timeout=60)
    shutil.rmtree(prefix, ignore_errors=True)


def _winpath(p: Path) -> str:
    """A Unix path as wine sees it (drive Z: is /)."""
    return "Z:" + str(p.resolve()).replace("/", "\\")


def parse(stdout: str) -> dict[str, float]:
    out = {}
    for line in stdout.splitlines():
        m = re.match(r"^(\w+\.\S+) = (\S+)\s*$", line)
        if m:
            out[m.group(1)] = float(m.group(2))
    return out


def rel_diff(a: float, b: float) -> float:
    return 0.0 if a == b else abs(a - b) / max(abs(a), abs(b))


@pytest.fixture(scope="session")
def unpacked(dual, tmp_path_factory):
    d = tmp_path_factory.mktemp("NativeAuvPlant")
    with zipfile.ZipFile(dual) as z:
        z.extractall(d)
    return d


def _compare(lin: dict, win: dict):
    assert lin.keys() == win.keys() and lin
    diffs = {k: rel_diff(lin[k], win[k]) for k in lin}
    bad = {k: (lin[k], win[k]) for k in lin
           if not math.isclose(lin[k], win[k], rel_tol=REL_TOL, abs_tol=1e-300)}
    assert not bad, bad
    return max(diffs.values()), max(diffs, key=diffs.get)


def test_host_exe_needs_only_system_dlls(hosts):
    probs = P.check_pe_dll(hosts[1], required=())
    assert [p for p in probs if "not a DLL" not in p] == []


def test_win64_dll_under_wine_matches_the_linux64_so(hosts, wine, unpacked):
    t0 = time.perf_counter()
    lin = subprocess.run([str(hosts[0]), *PLANT_RUN, f"plant={unpacked}"], capture_output=True,
                         text=True, timeout=300)
    t_lin = time.perf_counter() - t0
    assert lin.returncode == 0, lin.stderr
    t0 = time.perf_counter()
    win = wine([*PLANT_RUN, f"plant={_winpath(unpacked)}"])
    t_win = time.perf_counter() - t0
    assert win.returncode == 0, win.stderr
    assert "# platform = win64" in win.stdout and "# platform = linux64" in lin.stdout
    assert "34 of 34 FMI 2.0 functions found" in win.stdout
    assert "steps = 10000 of 10000, t = 100" in win.stdout
    a, b = parse(lin.stdout), parse(win.stdout)
    assert len(a) == 15 and abs(a["plant.x"] - 60.0) > 10.0     # it moved: 100 s happened
    worst, name = _compare(a, b)
    loop = re.search(r"step loop wall seconds = (\S+)", win.stdout).group(1)
    print(f"\nwine: first start (new prefix) {wine.first_start:.2f} s; run {t_win:.3f} s "
          f"(step loop {loop} s); linux {t_lin:.3f} s; max relative difference {worst:.3g} "
          f"({name}); outputs identical: {sum(a[k] == b[k] for k in a)}/{len(a)}")


def test_two_connected_instances_under_wine_match_linux(hosts, wine, unpacked):
    """The host's loop of several FMUs (the shape of a plant + controller run): instance b is
    driven by instance a's surge speed as its current speed."""
    args = ["-n", "2000", "-h", "0.05", "-s", "a.tau_X=3", "-s", "a.tau_N=0.1",
            "-s", "b.tau_X=2", "-s", "b.tau_N=-0.05", "-c", "a.u=b.current_speed",
            "-c", "a.psi=b.current_direction", "-p", "a.x", "-p", "b.x", "-p", "b.y", "-p", "b.psi"]
    lin = subprocess.run([str(hosts[0]), *args, f"a={unpacked}", f"b={unpacked}"],
                         capture_output=True, text=True, timeout=300)
    assert lin.returncode == 0, lin.stderr
    win = wine([*args, f"a={_winpath(unpacked)}", f"b={_winpath(unpacked)}"])
    assert win.returncode == 0, win.stderr
    a, b = parse(lin.stdout), parse(win.stdout)
    assert list(a) == ["a.x", "b.x", "b.y", "b.psi"]
    _compare(a, b)


def test_host_reports_fmi_errors_under_wine(hosts, wine, unpacked):
    """An FMI error inside the DLL (theta0 beyond theta_max at initialization) reaches the host
    as status and log line, as on Linux."""
    args = ["-n", "10", "-s", "plant.theta0=2.0", f"plant={_winpath(unpacked)}"]
    win = wine(args)
    assert win.returncode == 1 and "theta0" in win.stderr, win.stderr


def test_native_closed_loop_under_wine_matches_linux(duals, hosts, wine, tmp_path, capsys):
    """Issue 16 item 3: 100 s of the one-AUV loop with every block native (NativeAuvPlant,
    NativePPController, NativeFormationReference, NativeOceanDisturbance; h = 0.01, 10,000
    steps) -- the win64 DLLs under wine against the linux64 .so files, final state of every
    output of every instance to 1e-9 relative."""
    import copy

    import c_host
    import host_util

    from pppauv_cosim.execution.run import setup
    sc = copy.deepcopy(host_util.ONE_AUV)
    sc["fmus"] = {"plant": "builtin:NativeAuvPlant", "controller": "builtin:NativePPController",
                  "reference": "builtin:NativeFormationReference",
                  "disturbance": "builtin:NativeOceanDisturbance"}
    sc["simulation"]["stop"] = 100.0
    system = setup(sc)
    assert sorted(i.fmu.path.stem for i in system.instances.values()) == sorted(VEHICLE)
    assert all(P.fmu_platforms(i.fmu.path) == ["linux64", "win64"]
               for i in system.instances.values())
    folders = c_host.unpack(system, tmp_path)
    t0 = time.perf_counter()
    lin = subprocess.run([str(hosts[0]), *c_host.host_args(system, folders)],
                         capture_output=True, text=True, timeout=300)
    t_lin = time.perf_counter() - t0
    assert lin.returncode == 0, lin.stderr
    t0 = time.perf_counter()
    win = wine(c_host.host_args(system, folders, path=_winpath))
    t_win = time.perf_counter() - t0
    assert win.returncode == 0, win.stderr[-3000:]
    assert "# platform = win64" in win.stdout and "# platform = linux64" in lin.stdout
    assert win.stdout.count("34 of 34 FMI 2.0 functions found") == 4
    assert "steps = 10000 of 10000, t = 100" in win.stdout
    for n in ("NativeAuvPlant.dll", "NativePPController.dll", "NativeFormationReference.dll",
              "NativeOceanDisturbance.dll"):
        assert n in win.stdout
    a, b = parse(lin.stdout), parse(win.stdout)
    assert len(a) == 88                                 # every output of the four instances
    # it converged onto the R = 60 m helix from (52, 10), radius 52.95 m
    assert abs(math.hypot(a["auv.x"], a["auv.y"]) - 60.0) < 0.1 and abs(a["auv_ctrl.e_x"]) < 0.05
    worst, name = _compare(a, b)
    with capsys.disabled():
        print(f"\n  wine, all-native one-AUV loop 100 s: run {t_win:.2f} s (step loop "
              f"{c_host.loop_seconds(win.stdout):.3f} s), linux {t_lin:.2f} s (step loop "
              f"{c_host.loop_seconds(lin.stdout):.3f} s); max relative difference {worst:.3g} "
              f"({name}); identical {sum(a[k] == b[k] for k in a)}/{len(a)}")
