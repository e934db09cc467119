"""Observer residual band with and without FMI input derivatives (issue 12 item 2).

The §6.2 PP-IFTSMC AUV of scenarios/controller_comparison.toml (the other laws dropped) with a
plant declaring canInterpolateInputs and a disturbance declaring maxOutputDerivativeOrder = 1
(the native NativeAuvPlant and NativeOceanDisturbance), run with
``simulation.input_derivatives = "off"`` (U_d held) and ``"auto"`` (ramp); prints per channel the
measured band max|Ud - Ud_hat| (t >= 20 s), the floor model's prediction (h or h/2 times the
measured sup|dUd/dt|) and their ratio.

    python benchmarks/input_derivatives_band.py STOP PLANT.fmu DISTURBANCE.fmu OUTDIR
"""
import copy
import json
import sys
import tomllib
from pathlib import Path

from pppauv_cosim import run_scenario

ROOT = Path(__file__).resolve().parents[1]
data = tomllib.loads((ROOT / "scenarios/controller_comparison.toml").read_text())
keep = ("pp_iftsmc", "pp_iftsmc_ref", "pp_iftsmc_ctrl", "pp_iftsmc_dist")
data["instances"] = {k: v for k, v in data["instances"].items() if k in keep}
data["connect_by_name"] = [c for c in data["connect_by_name"] if c["from"] in keep and c["to"] in keep]
stop = float(sys.argv[1])
data["fmus"]["plant"] = str(Path(sys.argv[2]).resolve())
data["fmus"]["disturbance"] = str(Path(sys.argv[3]).resolve())
outdir = Path(sys.argv[4])
data["simulation"]["stop"] = stop
for mode in ("off", "auto"):
    d = copy.deepcopy(data)
    d["simulation"]["input_derivatives"] = mode
    out = outdir / f"derivatives-{mode}"
    res = run_scenario(d, out_dir=out, overwrite=True)
    doc = json.loads((out / "metrics.json").read_text())
    meta = json.loads((out / "metadata.json").read_text())
    print(mode, res.status, meta["input_derivatives"]["links"][:1], len(meta["input_derivatives"]["links"]))
    for r in doc["rows"]:
        print(f"  {r['channel']:5s} band {r['residual_band']:.5f} pred {r['residual_pred']:.5f} "
              f"ratio {r['residual_pred_ratio']:.3f}  sup|dUd| {r['sup_Ud_dot']:.4f}  "
              f"h*sup {0.01*r['sup_Ud_dot']:.5f} h/2*sup {0.005*r['sup_Ud_dot']:.5f}  "
              f"max|U| {r['max_abs_U']:.3f} t_s {r['settling_time']}  model {r['residual_model']}")
