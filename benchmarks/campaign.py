"""Campaign throughput against its co-simulation floor. Not part of the test suite.

    python -m benchmarks.campaign                  # 40 runs, 2 workers, best of 2
    python -m benchmarks.campaign --runs 80 --repeat 1 --subprocess

Runs ``pppauv-cosim sweep scenarios/formation_monte_carlo.toml`` with the four native blocks
(``--set fmus.*="builtin:Native..."``, 120 s runs) into a fresh folder and prints: the campaign's
throughput (summary.json ``throughput_runs_per_hour``: runs over the execution wall time), the
floor (runs/hour if only the co-simulation ran: workers × 3600 s / the mean co-simulation wall
time of a run, status.json ``wall_time``), their ratio, the target (≥ 25 000 runs/hour), the
CPU time of the whole command (Dask cluster included) per run and the 1-minute load average
(the machine may be shared: the CPU time and the ratio to the floor are the steadier numbers).
``--subprocess`` starts every run process as a fresh interpreter (``sweep.fork = false``)
instead of a fork of the warm Dask worker, for comparison.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios" / "formation_monte_carlo.toml"
NATIVE = {"plant": "NativeAuvPlant", "controller": "NativePPController",
          "reference": "NativeFormationReference", "disturbance": "NativeOceanDisturbance"}
TARGET = 25_000.0


def once(runs: int, workers: int, fork: bool, out: Path) -> dict:
    exe = Path(sys.executable).with_name("pppauv-cosim")
    cmd = [str(exe) if exe.exists() else sys.executable, "sweep", str(SCEN), "--runs", str(runs),
           "--workers", str(workers), "--out", str(out), "--no-plots", "-q"]
    if not exe.exists():
        cmd[1:1] = ["-m", "pppauv_cosim.cli"]
    for k, v in NATIVE.items():
        cmd += ["--set", f'fmus.{k}="builtin:{v}"']
    if not fork:
        cmd += ["--set", "sweep.fork=false"]
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: exit {r.returncode}: {r.stderr[-800:]}")
    summary = json.loads((out / "summary.json").read_text())
    walls = []
    for st in (out / "runs").glob("*/status.json"):
        w = json.loads(st.read_text()).get("wall_time")
        if w:
            walls.append(float(w))
    mean = sum(walls) / len(walls)
    return {"throughput": float(summary["throughput_runs_per_hour"]), "cosim_mean": mean,
            "floor": workers * 3600.0 / mean, "ok": summary.get("status_counts", {}),
            "cpu_per_run": cpu / runs, "load": os.getloadavg()[0]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--subprocess", action="store_true")
    a = ap.parse_args(argv)
    best = None
    with tempfile.TemporaryDirectory(prefix="pppauv-camp-") as tmp:
        for i in range(a.repeat):
            r = once(a.runs, a.workers, not a.subprocess, Path(tmp) / f"c{i}")
            print(f"  repeat {i + 1}: {r['throughput']:.0f} runs/hour (floor {r['floor']:.0f}, "
                  f"co-simulation {r['cosim_mean']:.3f} s a run; CPU of the whole command "
                  f"{r['cpu_per_run']:.3f} s a run; load average {r['load']:.2f}; {r['ok']})",
                  flush=True)
            best = r if best is None or r["throughput"] > best["throughput"] else best
    mode = "fresh interpreter per run" if a.subprocess else "forked from the warm worker"
    print(f"campaign ({a.runs} runs, {a.workers} workers, {mode}): {best['throughput']:.0f} "
          f"runs/hour; floor (co-simulation only) {best['floor']:.0f} runs/hour; "
          f"{100 * best['throughput'] / best['floor']:.0f} % of the floor; target "
          f"{TARGET:.0f}: {'met' if best['throughput'] >= TARGET else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
