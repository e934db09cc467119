"""Every FMU run the way a third-party host runs it with its own defaults (a CI step and the
tests of tests/test_fmu_defaults.py).

* :func:`fmpy_defaults(fmu)` -- ``fmpy.simulate_fmu(fmu)`` with no simulation arguments (FMPy
  takes start, stop and step from the DefaultExperiment); only a logger is passed, to collect
  the FMU's messages. Returns (number of samples, FMPy's step, messages with status >= Error).
* :func:`c_host_defaults(host, fmu, tmp, n=20)` -- the project's C host (tests/fmu_host) on the
  extracted native FMU for n steps of the DefaultExperiment's stepSize from its startTime, inputs
  at their start values. Returns the CompletedProcess.

By hand (CI): ``python tests/host_defaults.py build/*.fmu`` prints one line per FMU and exits 1 if
an FMU reports an Error (or FMPy raises).
"""
from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

ERROR = 3


def default_experiment(fmu) -> dict:
    """The DefaultExperiment attributes of ``fmu`` as floats ({} without one)."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    de = root.find("DefaultExperiment")
    return {} if de is None else {k: float(v) for k, v in de.attrib.items()}


def fmpy_defaults(fmu):
    from fmpy import simulate_fmu

    errors = []

    def logger(env, instance, status, category, message):
        if status >= ERROR:
            errors.append((status, (message or b"").decode("utf-8", "replace")))

    r = simulate_fmu(str(fmu), logger=logger)
    step = float(r["time"][1] - r["time"][0]) if len(r) > 1 else float("nan")
    return len(r), step, errors


def python_env() -> dict:
    """What a C host needs for a pythonfmu FMU: libpython preloaded, this interpreter's
    site-packages on PYTHONPATH (numpy)."""
    import os
    import sysconfig

    lib = os.path.join(sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("LDLIBRARY"))
    return dict(os.environ, LD_PRELOAD=lib, PYTHONPATH=sysconfig.get_paths()["purelib"])


def c_host_defaults(host, fmu, tmp: Path, n: int = 20, step: float | None = None,
                    env: dict | None = None, log: bool = False):
    """The C host on ``fmu`` for n steps of the DefaultExperiment's stepSize (or ``step``)."""
    de = default_experiment(fmu)
    d = Path(tmp) / Path(fmu).stem
    with zipfile.ZipFile(fmu) as z:
        z.extractall(d)
    h = de["stepSize"] if step is None else step
    args = [str(host), "-n", str(n), "-h", repr(h), "-t", repr(de.get("startTime", 0.0)),
            *(["-l"] if log else []), f"m={d}"]
    return subprocess.run(args, capture_output=True, text=True, timeout=300, env=env)


def main(argv=None) -> int:
    bad = 0
    for fmu in argv if argv is not None else sys.argv[1:]:
        try:
            n, step, errors = fmpy_defaults(fmu)
        except Exception as exc:  # noqa: BLE001 - FMPy raises FMICallException for fmi2Error
            print(f"  {fmu}: fmpy.simulate_fmu with its defaults failed: {exc}")
            bad += 1
            continue
        if errors:
            print(f"  {fmu}: {len(errors)} Error message(s): {errors[0][1][:300]}")
            bad += 1
        else:
            print(f"  {fmu}: fmpy.simulate_fmu with its defaults: {n} samples, h = {step:g} s, "
                  "no Error")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
