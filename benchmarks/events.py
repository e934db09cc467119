"""Cost of scenario events in the master loop (issue 15): the one-follower formation without
events, with an event that ends early (the hook is removed after its reset), and with a scale
event active for the whole run (the hook runs at every macro step of f1's plant).

    python -m benchmarks.events [--stop 20] [--repeat 3]

Runs in this process (``--in-process`` semantics, no postprocessing), interleaved, best of
``repeat``; prints the run's wall time (instantiation included) and microseconds per macro step.
Measured 2026-12-17 on the shared 2-core machine (``--stop 20 --repeat 3``): 1.656 s, 1.621 s and
1.635 s -- no difference above the noise.
"""
from __future__ import annotations

import argparse
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CASES = {
    "no events": [],
    "event reset at 1 s": [{"time": 0.0, "target": "f1.tau_X", "action": "scale", "value": 1.0},
                           {"time": 1.0, "target": "f1.tau_X", "action": "reset"}],
    "scale active all run": [{"time": 0.0, "target": "f1.tau_X", "action": "scale",
                              "value": 1.0}],
}


def _scenario(stop, events, out):
    d = tomllib.loads((ROOT / "scenarios" / "formation.toml").read_text())
    d["simulation"]["stop"] = stop
    d["formation"]["followers"] = 1
    d["outputs"]["directory"] = str(out)
    if events:
        d["events"] = events
    return d


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.events", description=__doc__.split("\n")[0])
    ap.add_argument("--stop", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    from pppauv_cosim.execution.run import run_system, setup

    best = {k: float("inf") for k in CASES}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeat):
            for name, evs in CASES.items():
                system = setup(_scenario(args.stop, evs, Path(tmp) / f"{r}"))
                res = run_system(system, postprocess=False)
                assert res.ok, res.message
                best[name] = min(best[name], res.wall_time)
                n = system.simulation.n_steps
    print(f"one-follower formation, {args.stop:g} s ({n} macro steps), best of {args.repeat}:")
    for name, w in best.items():
        print(f"  {name:22s} {w:7.3f} s  {1e6 * w / n:7.1f} us/step")


if __name__ == "__main__":
    main()
