"""Post-processing (metrics, figures, report.html) against the co-simulation, as the CLI runs it.
Not part of the test suite.

    python -m benchmarks.postprocess                 # the three cases, best of 2
    python -m benchmarks.postprocess --repeat 3 --cases f60,f64

Cases (all four blocks native, scenarios/formation_native.toml):

* ``f60``  -- the formation, 60 s simulated;
* ``f1500`` -- the formation, 1500 s (the README's main job with the native blocks);
* ``f64``  -- 64 followers, 20 s.

Each case runs the command ``pppauv-cosim SCENARIO --out DIR --overwrite`` in a child process
(stderr not a terminal, so the post-processing prints its ``progress:`` lines), once with and once
without ``--no-postprocess``, and prints per case: the co-simulation's wall time (status.json),
the command's wall and CPU time and peak resident memory (os.wait4 of the command: the largest of
the CLI and its worker), the post-processing time the run reported (``progress: post-processing:
done``), its share of the command, and the target: post-processing ≤ co-simulation + 1 s (f60),
≤ 3 s (f1500), ≤ 3 s and memory ≤ 2× the run without post-processing (f64). Times are the best of
``--repeat``; on a shared machine the CPU times are the steadier numbers.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios" / "formation_native.toml"
CASES = {
    "f60": (["--stop", "60"], "post ≤ co-simulation + 1 s"),
    "f1500": ([], "post ≤ 3 s"),
    "f64": (["--stop", "20", "--set", "formation.followers=64"], "post ≤ 3 s, memory ≤ 2×"),
}


def _cli() -> list:
    exe = Path(sys.executable).with_name("pppauv-cosim")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "pppauv_cosim.cli"]


def run_once(args, out: Path, post: bool) -> dict:
    cmd = _cli() + [str(SCEN), "--out", str(out), "--overwrite"] + args + \
        ([] if post else ["--no-postprocess"])
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT)
    err = proc.stderr.read()
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {err[-500:]}")
    st = json.loads((out / "status.json").read_text())
    m = re.search(r"progress: post-processing: done \(([\d.]+) s\)", err)
    return {"wall": wall, "cpu": ru.ru_utime + ru.ru_stime, "rss_mb": ru.ru_maxrss / 1024.0,
            "cosim": float(st.get("wall_time") or 0.0),
            "post": float(m.group(1)) if m else None,
            "figures": len(list(out.glob("*.png")))}


def bench(case: str, repeat: int, tmp: Path) -> dict:
    args, target = CASES[case]
    best = {True: None, False: None}
    for _ in range(repeat):
        for post in (False, True):          # interleaved: load from others hits both alike
            r = run_once(args, tmp / f"{case}_{int(post)}", post)
            b = best[post]
            best[post] = r if b is None else {k: min(b[k], r[k]) if b[k] is not None and
                                              r[k] is not None else (b[k] or r[k])
                                              for k in r}
    on, off = best[True], best[False]
    post_cmd = on["wall"] - off["wall"]
    share = post_cmd / on["wall"] if on["wall"] > 0 else float("nan")
    if case == "f60":
        ok = on["post"] is not None and on["post"] <= on["cosim"] + 1.0
    elif case == "f64":
        ok = on["post"] is not None and on["post"] <= 3.0 and on["rss_mb"] <= 2 * off["rss_mb"]
    else:
        ok = on["post"] is not None and on["post"] <= 3.0
    return {"case": case, "target": target, "with": on, "without": off,
            "post_of_command": post_cmd, "share": share, "met": ok}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--json", default=None, metavar="FILE")
    a = ap.parse_args(argv)
    out = []
    with tempfile.TemporaryDirectory(prefix="pppauv-post-") as tmp:
        for case in [c.strip() for c in a.cases.split(",") if c.strip()]:
            r = bench(case, a.repeat, Path(tmp))
            out.append(r)
            on, off = r["with"], r["without"]
            print(f"{case:6s} co-simulation {on['cosim']:.2f} s | command {on['wall']:.2f} s "
                  f"(cpu {on['cpu']:.2f} s, {on['rss_mb']:.0f} MB, {on['figures']} figures) | "
                  f"--no-postprocess {off['wall']:.2f} s (cpu {off['cpu']:.2f} s, "
                  f"{off['rss_mb']:.0f} MB)")
            post = "?" if on["post"] is None else f"{on['post']:.2f} s"
            print(f"       post-processing {post} (reported by the run); command − "
                  f"--no-postprocess {r['post_of_command']:.2f} s = {100 * r['share']:.0f} % of "
                  f"the command; target {r['target']}: {'met' if r['met'] else 'NOT met'}",
                  flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
