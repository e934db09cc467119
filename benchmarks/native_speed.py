"""The all-native formation against the pythonfmu formation, side by side (issue 10 item 5).

    python -m benchmarks.native_speed [--followers 2,16] [--repeat 3] [--stop 200]
    python -m benchmarks.run --sections native        # the same, as a section of the benchmark

1. the command itself, ``pppauv-cosim SCENARIO --stop 200 --no-postprocess --quiet`` (worker
   process, as users run it) for scenarios/formation.toml (pythonfmu blocks) and
   scenarios/formation_native.toml (the four native C blocks) at N = 2 and N = 16 followers
   (``--set formation.followers=N``), each with the default master (``simulation.master =
   "auto"``: the compiled loop, execution/cloop.c) and with the Python master
   (``--set simulation.master="python"``, the loop of before issue 10): wall time and CPU time
   (user + system of the command and its worker, ``os.wait4``), best of ``--repeat``, the
   runs of one N interleaved so that load from other processes hits all alike; the ratios
   pythonfmu / native.  Both commands, pythonfmu and native alike, run with
   ``PYTHONDONTWRITEBYTECODE`` removed from their environment (:func:`user_env`), as in a user's
   shell: Python caches the package's bytecode (``__pycache__``) as it does for users; a sandbox
   that sets the variable would otherwise make every command recompile ~110 modules (~0.1 s, a
   fixed cost that hits the short native command hardest).  Nothing else differs between the two;
2. the master's own overhead per vehicle-step: the native formation's loop with every FMI
   function of the loop and the recording replaced by a C function (benchmarks/instrument.py's
   no-op idea) -- once returning the values unchanged, once writing fresh values on every get
   (so every recorded value is formatted anew: the compiled loop skips formatting a value whose
   bits did not change) -- for the compiled and the Python master (CPU time of the loop, all
   signals recorded every 0.1 s as in the scenario; ``simulation.input_derivatives = "off"``:
   the stand-ins are the loop's Set/DoStep/Get, section 1 measures the derivative calls).
"""
from __future__ import annotations

import argparse
import ctypes
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SCEN = {"pythonfmu": ROOT / "scenarios" / "formation.toml",
        "native": ROOT / "scenarios" / "formation_native.toml"}
MASTERS = ("auto", "python")

_FRESH_C = r"""
#include <stddef.h>
static double next_real = 0.123456789;
static int next_int = 0;
int fresh_reals(void *c, const unsigned int *vr, size_t n, double *v)
{ (void)c; (void)vr; for (size_t i = 0; i < n; i++) { next_real += 0.7071067811865476; v[i] = next_real; } return 0; }
int fresh_ints(void *c, const unsigned int *vr, size_t n, int *v)
{ (void)c; (void)vr; for (size_t i = 0; i < n; i++) v[i] = (next_int++ & 1); return 0; }
int same_values(void *c, const unsigned int *vr, size_t n, void *v)
{ (void)c; (void)vr; (void)n; (void)v; return 0; }
int noop_dostep(void *c, double t, double h, int flag)
{ (void)c; (void)t; (void)h; (void)flag; return 0; }
"""
_LIB: list = []


def _lib():
    if not _LIB:
        cc = shutil.which("gcc") or shutil.which("cc")
        if cc is None:
            raise RuntimeError("no C compiler")
        d = Path(tempfile.mkdtemp(prefix="pppauv-fresh-"))
        (d / "fresh.c").write_text(_FRESH_C)
        subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", str(d / "libfresh.so"),
                        str(d / "fresh.c")], check=True, capture_output=True)
        _LIB.append(ctypes.CDLL(str(d / "libfresh.so")))
    return _LIB[0]


# ---------------------------------------------------------------------------------- 1: CLI

def user_env() -> dict:
    """The environment of the measured commands: this process's, less ``PYTHONDONTWRITEBYTECODE``
    (a user's shell lets Python cache bytecode; the same for the pythonfmu and the native
    command)."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def run_cli(scenario, N, stop, master):
    """(wall, cpu) of one ``pppauv-cosim`` command (cpu: user + sys of it and its children)."""
    exe = shutil.which("pppauv-cosim") or str(Path(sys.executable).with_name("pppauv-cosim"))
    out = Path(tempfile.mkdtemp(prefix="pppauv-native-speed-"))
    cmd = [exe, str(scenario), "--stop", str(stop), "--no-postprocess", "--quiet",
           "--out", str(out / "run"), "--set", f"formation.followers={N}"]
    if master != "auto":
        cmd += ["--set", f'simulation.master="{master}"']
    env = user_env()
    w0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - w0
    err = p.stderr.read().decode(errors="replace")
    p.stderr.close()
    shutil.rmtree(out, ignore_errors=True)
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {code}: {err.strip()[-300:]}")
    return wall, ru.ru_utime + ru.ru_stime


def side_by_side(Ns, stop, repeat, out):
    res = {}
    for N in Ns:
        for _ in range(repeat):
            for which in ("pythonfmu", "native"):
                for master in MASTERS:
                    w, c = run_cli(SCEN[which], N, stop, master)
                    key = (N, which, master)
                    best = res.get(key)
                    res[key] = (min(w, best[0]), min(c, best[1])) if best else (w, c)
    cmd = "pppauv-cosim SCENARIO --stop %g --no-postprocess --quiet --set formation.followers=N" % stop
    out(f"  command: {cmd} [--set simulation.master=\"python\"]; best of {repeat}, interleaved")
    out("  environment: as a user's shell, PYTHONDONTWRITEBYTECODE removed (bytecode cached), "
        "both formations alike")
    out(f"  {'N':>3} {'master':<8} | {'pythonfmu wall':>14} {'cpu':>7} | {'native wall':>11} "
        f"{'cpu':>7} | {'ratio wall':>10} {'cpu':>6}")
    for N in Ns:
        for master in MASTERS:
            pw, pc = res[(N, "pythonfmu", master)]
            nw, nc = res[(N, "native", master)]
            label = "compiled" if master == "auto" else "python"
            out(f"  {N:>3} {label:<8} | {pw:>13.2f}s {pc:>6.2f}s | {nw:>10.2f}s {nc:>6.2f}s | "
                f"{pw / nw:>9.1f}x {pc / nc:>5.1f}x")
    for N in Ns:
        pw, pc = res[(N, "pythonfmu", "python")]
        nw, nc = res[(N, "native", "auto")]
        out(f"  N = {N}: the native formation (default, compiled loop) against the pythonfmu "
            f"formation with the Python master of before: {pw / nw:.1f}x wall, {pc / nc:.1f}x cpu")
    return res


# ------------------------------------------------------------------------- 2: the overhead

def _noop_master(fresh):
    from benchmarks.instrument import TimedMaster

    class FakeFMIMaster(TimedMaster):
        """The real FMUs instantiated and initialized; the loop runs on C stand-ins."""

        def _loop(self, *args):
            lib = _lib()

            def fn_for(template, kind):
                proto = ctypes.CFUNCTYPE(template.restype, *template.argtypes)
                target = lib.same_values
                if fresh:
                    target = lib.fresh_reals if kind == "R" else lib.fresh_ints
                return proto(ctypes.cast(target, ctypes.c_void_p).value)

            for s in self._ordered:
                s.ins = [(fn_for(fn, "set"), vr, n, buf) for fn, vr, n, buf in s.ins]
                s.outs = [(fn_for(fn, k), vr, n, buf, k) for fn, vr, n, buf, k in s.outs]
                proto = ctypes.CFUNCTYPE(s.do_step.restype, *s.do_step.argtypes)
                s.do_step = proto(ctypes.cast(lib.noop_dostep, ctypes.c_void_p).value)
            self._rec_calls = [(s, fn_for(fn, k), vr, n, buf, k)
                               for s, fn, vr, n, buf, k in self._rec_calls]
            super()._loop(*args)

    return FakeFMIMaster


def overhead(N, stop, master, fresh, repeat=2):
    """us of loop CPU per vehicle-step of the native formation with C stand-ins for the FMUs."""
    from benchmarks.instrument import make_recorder
    from pppauv_cosim.execution.run import setup

    # input derivatives off: the stand-ins replace the loop's Set/DoStep/Get (derivatives.install
    # would wrap do_step in Python, and its calls have another signature)
    system = setup(SCEN["native"], [f"simulation.stop={stop}", f"formation.followers={N}",
                                    f'simulation.master="{master}"',
                                    'simulation.input_derivatives="off"'])
    cls = _noop_master(fresh)
    best, kind = None, None
    for _ in range(repeat):
        rec = make_recorder(system)
        m = cls(system, recorder=rec)
        try:
            m.run()
        finally:
            rec.close()
            shutil.rmtree(rec.run_dir, ignore_errors=True)
        us = m.loop_cpu / system.simulation.n_steps / len(system.vehicles) * 1e6
        best = us if best is None else min(best, us)
        kind = m.loop_kind
    return best, kind


def overhead_table(Ns, stop, out):
    out("  loop CPU per vehicle-step [us], native formation, every FMI call a C stand-in, all "
        "signals recorded every 0.1 s:")
    out(f"  {'N':>3} {'master':<9} {'values unchanged':>16} {'fresh values':>13}")
    rows = {}
    for N in Ns:
        for master in ("compiled", "python"):
            st = stop if master == "compiled" else min(stop, 20.0)
            a, ka = overhead(N, st, master, fresh=False)
            b, kb = overhead(N, st, master, fresh=True)
            rows[(N, master)] = (a, b)
            out(f"  {N:>3} {ka:<9} {a:>16.2f} {b:>13.2f}")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.native_speed")
    ap.add_argument("--followers", default="2,16")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--stop", type=float, default=200.0)
    ap.add_argument("--sections", default="cli,overhead")
    args = ap.parse_args(argv)
    Ns = [int(x) for x in args.followers.split(",")]
    section(Ns, args.stop, args.repeat, print, set(args.sections.split(",")))
    return 0


def section(Ns, stop, repeat, out, parts=("cli", "overhead")):
    from pppauv_cosim.fmus.build import ensure_built

    ensure_built(["AuvPlant", "PPController", "FormationReference", "OceanDisturbance",
                  "NativeAuvPlant", "NativePPController", "NativeFormationReference",
                  "NativeOceanDisturbance"], log=None)
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    out(f"\n8. the all-native formation against the pythonfmu formation (issue 10), "
        f"{stop:g} s, N = {', '.join(map(str, Ns))} followers; load average {load:.2f}")
    res = {}
    if "cli" in parts:
        res["cli"] = side_by_side(Ns, stop, repeat, out)
    if "overhead" in parts:
        res["overhead"] = overhead_table(Ns, stop, out)
    return res


if __name__ == "__main__":
    sys.exit(main())
