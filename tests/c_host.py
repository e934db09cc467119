"""The project's C host (tests/fmu_host/fmu_host.c) driven from a checked System: compile it, turn
the System's instances, parameters, input starts and connections into its command line, parse
what it prints (tests/test_native_hosts.py, tests/test_win64.py).

fmu_host is a Jacobi fixed-step master with our time arithmetic (t_m = start + m*h, h_m = h):
before every step all connections are copied (outputs at t_m -> inputs), then every instance
steps. In initialization mode it sets the parameters and starts, copies every connection once in
the System's order, and exits initialization mode.
"""
from __future__ import annotations

import re
import subprocess
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HOST_SRC = ROOT / "tests" / "fmu_host" / "fmu_host.c"
FLAGS = ["-O2", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"]


def compile_host(out: Path, cc: str = "gcc", windows: bool = False) -> Path:
    """fmu_host built with ``cc`` (gcc for linux64; mingw-w64 with ``windows`` for win64)."""
    from pppauv_cosim.fmus import native_build as nb
    cmd = [cc, *FLAGS, f"-I{nb.fmi_headers_dir()}", str(HOST_SRC), "-o", str(out)]
    cmd += ["-static-libgcc", "-static", "-s"] if windows else ["-ldl"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return out


def _text(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)          # shortest round-trip form: strtod gives the same double
    return str(v)


def unpack(system, into: Path) -> dict[str, Path]:
    """Extract each FMU of the system once: {instance name: folder}."""
    folders: dict[Path, Path] = {}
    out = {}
    for name, inst in system.instances.items():
        p = Path(inst.fmu.path)
        if p not in folders:
            d = into / p.stem
            with zipfile.ZipFile(p) as z:
                z.extractall(d)
            folders[p] = d
        out[name] = folders[p]
    return out


def host_args(system, folders: dict[str, Path], path=str) -> list[str]:
    """fmu_host arguments running ``system`` for its n_steps of its step; ``path(folder)`` writes
    an FMU folder as the host sees it (e.g. Z:\\... under wine). Prints every output at the end."""
    sim = system.simulation
    args = ["-n", str(sim.n_steps), "-h", repr(sim.step), "-t", repr(sim.start)]
    for name, inst in system.instances.items():
        for s in inst.parameters + inst.starts:
            args += ["-s", f"{name}.{s.var.name}={_text(s.value)}"]
    for c in system.connections:
        if c.gain != 1.0 or c.offset != 0.0:
            raise ValueError(f"fmu_host connects without gain/offset: {c.key}")
        args += ["-c", f"{c.src}.{c.src_var.name}={c.dst}.{c.dst_var.name}"]
    args += [f"{name}={path(folders[name])}" for name in system.instances]
    return args


def parse(stdout: str) -> dict[str, float]:
    """{"INST.VAR": value} of the host's final print."""
    out = {}
    for line in stdout.splitlines():
        m = re.match(r"^(\w+\.\S+) = (\S+)\s*$", line)
        if m:
            out[m.group(1)] = float(m.group(2))
    return out


def loop_seconds(stdout: str) -> float:
    return float(re.search(r"step loop wall seconds = (\S+)", stdout).group(1))


def final_differences(series: dict, final: dict[str, float]):
    """Max |d| / max(|x|, 1) between the last sample of ``series`` and the host's final values,
    over the signals both have: (max relative, worst signal, identical count, compared count)."""
    worst, name, same, n = 0.0, None, 0, 0
    for k, v in final.items():
        if k not in series:
            continue
        a = float(series[k][-1])
        n += 1
        same += a == v
        r = abs(a - v) / max(abs(a), 1.0)
        if r > worst:
            worst, name = r, k
    return worst, name, same, n
