"""``pppauv-cosim crosscheck OUTDIR`` (issue 4 item 6): an fmi-cross-check submission for each of
the five FMUs in the folder layout of the rules (fmus/2.0/cs/linux64/pppauv-cosim/<version>/
<Model>/ with the FMU, _in.csv, _ref.csv, _ref.opt, README.md), plus FMPy's import results,
checked by fmpy's own cross-check validation (fmpy.cross_check.validate_vendor_repo)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from pppauv_cosim import __version__

from pppauv_cosim import cli

NAMES = ["AuvPlant", "PPController", "FormationReference", "OceanDisturbance", "NativeAuvPlant"]
WITH_INPUTS = {"AuvPlant", "PPController", "NativeAuvPlant"}


@pytest.fixture(scope="module")
def submission(tmp_path_factory):
    out = tmp_path_factory.mktemp("xc")
    assert cli.main(["crosscheck", str(out), "--stop", "5"]) == 0
    return out


def _model_dir(out, model):
    return out / "fmus" / "2.0" / "cs" / "linux64" / "pppauv-cosim" / __version__ / model


def test_layout_and_files_follow_the_rules(submission):
    from fmpy.util import read_csv, read_ref_opt_file
    from pppauv_cosim.fmus.build import ensure_built

    built = ensure_built(names=NAMES, log=None)
    for model in NAMES:
        d = _model_dir(submission, model)
        want = {f"{model}.fmu", f"{model}_ref.csv", f"{model}_ref.opt", "README.md"}
        if model in WITH_INPUTS:
            want.add(f"{model}_in.csv")
        assert {p.name for p in d.iterdir()} == want, model
        assert (d / f"{model}.fmu").read_bytes() == built[model].read_bytes()
        opt = read_ref_opt_file(str(d / f"{model}_ref.opt"))
        assert (opt["StartTime"], opt["StopTime"], opt["StepSize"]) == (0.0, 5.0, 0.01)
        ref = read_csv(d / f"{model}_ref.csv")
        assert ref["time"][0] == 0.0 and ref["time"][-1] == 5.0
        assert 1 <= len(ref.dtype.names) - 1 <= 10          # at most 10 variables
        header = (d / f"{model}_ref.csv").read_text().splitlines()[0]
        assert header.startswith('"time",') and header.count('"') == 2 * len(ref.dtype.names)
        for f in d.iterdir():                                # size limits of the rules
            assert f.stat().st_size < (10e6 if f.suffix == ".fmu" else 1e6), f
        if model in WITH_INPUTS:
            inp = read_csv(d / f"{model}_in.csv")
            assert len(inp) == 501                           # one row per step
        assert "Host requirements" in (d / "README.md").read_text()


def test_fmpy_cross_check_validation_is_clean(submission):
    from pppauv_cosim.interop.crosscheck import verify

    n_fmus, n_results, problems = verify(submission)
    assert (n_fmus, n_results, problems) == (5, 5, [])
    for model in NAMES:
        r = (submission / "results" / "2.0" / "cs" / "linux64" / "FMPy")
        found = list(r.glob(f"*/pppauv-cosim/{__version__}/{model}/passed"))
        assert len(found) == 1, model
        readme = (found[0].parent / "README.md").read_text()
        dev = float(readme.split("reference times: ")[1].split(" ")[0])
        assert dev < 1e-12, (model, dev)                     # FMPy reproduces the reference


def test_the_validation_catches_a_wrong_reference(submission, tmp_path):
    """The check is not vacuous: a reference scaled by 2 fails, an unknown variable is named."""
    import shutil

    from pppauv_cosim.interop.crosscheck import verify

    bad = tmp_path / "bad"
    shutil.copytree(submission, bad)
    ref = _model_dir(bad, "AuvPlant") / "AuvPlant_ref.csv"
    lines = ref.read_text().splitlines()
    scaled = [lines[0]] + [",".join([r.split(",")[0]] + [repr(2 * float(x) + 1.0)
                                                        for x in r.split(",")[1:]])
                           for r in lines[1:]]
    ref.write_text("\n".join(scaled) + "\n")
    ref2 = _model_dir(bad, "OceanDisturbance") / "OceanDisturbance_ref.csv"
    ref2.write_text(ref2.read_text().replace('"dist_x"', '"dist_q"', 1))
    _, _, problems = verify(bad)
    text = "\n".join(problems)
    assert "AuvPlant_out.csv" in text and "outside epsilon band" in text
    assert "'dist_q' does not exist" in text


def test_cli_errors(submission, capsys):
    assert cli.main(["crosscheck", str(submission), "--stop", "5"]) == 2   # never overwritten
    assert "exists" in capsys.readouterr().err
    assert cli.main(["crosscheck", str(submission), "NoSuchModel"]) == 2
    assert cli.main(["crosscheck", str(submission), "--stop", "0.001"]) == 2
    assert cli.main(["crosscheck", "--help"]) == 0
    # --overwrite replaces only our submission; one model, no FMPy results, no verification
    assert cli.main(["crosscheck", str(submission), "OceanDisturbance", "--stop", "5",
                     "--overwrite", "--no-results", "--no-verify"]) == 0
    assert os.listdir(_model_dir(submission, "OceanDisturbance").parent) == ["OceanDisturbance"]
    assert Path(submission / "results").exists()
