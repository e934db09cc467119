"""Setup checks: every class of bad scenario stops before any step with ONE line naming the file,
the key and the fix, exit status 2, no traceback."""
import subprocess
import sys
import textwrap

import pytest

from cosim_util import ROOT_DIR, bad_fmus, fixture_fmus, loop_toml, write  # noqa: F401
from pppauv_cosim.cli import main
from pppauv_cosim.setup.system import add_feasibility_check, build_system, remove_feasibility_check
from pppauv_cosim.setup.scenario import load_scenario


def two(fx, body, sim="stop = 1.0\nstep = 0.1", extra_fmus=""):
    return textwrap.dedent(f"""
        [simulation]
        {sim}
        [fmus]
        gain = "{fx['FixtureGain']}"
        integ = "{fx['FixtureIntegrator']}"
        clock = "{fx['FixtureClock']}"
        {extra_fmus}
        [instances.ctrl]
        fmu = "gain"
        [instances.plant]
        fmu = "integ"
        [instances.clk]
        fmu = "clock"
        """) + textwrap.dedent(body)


def check_fails(tmp_path, capsys, text, *needles):
    p = write(tmp_path, text)
    rc = main(["check", str(p)])
    out, errtxt = capsys.readouterr()
    assert rc == 2, (out, errtxt)
    assert "Traceback" not in errtxt
    lines = [l for l in errtxt.splitlines() if l.startswith("error:")]
    assert len(lines) == 1, errtxt
    line = lines[0]
    assert line.startswith(f"error: {p}: ") or line.startswith(f"error: {p} (--set"), line
    for n in needles:
        assert n in line, line
    return line


# --- FMU files -------------------------------------------------------------------------------


def test_missing_fmu_file(tmp_path, capsys):
    check_fails(tmp_path, capsys, '[fmus]\ng = "nothere.fmu"\n[instances.a]\nfmu = "g"\n',
                "fmus.g: file 'nothere.fmu' not found", "relative to the scenario file")


@pytest.mark.parametrize("kind,needle", [
    ("notzip", "is not an FMU (not a zip archive)"),
    ("nomd", "has no modelDescription.xml"),
    ("corrupt", "is a corrupt zip archive"),
    ("nobinary", "has no binary for this platform (binaries/linux64/FixtureGain.so missing; "
                 "platforms in it: win64)"),
])
def test_broken_fmu_files(tmp_path, capsys, fixture_fmus, kind, needle):
    bad = bad_fmus(tmp_path / "bad", fixture_fmus["FixtureGain"])
    check_fails(tmp_path, capsys, f'[fmus]\ng = "bad/{bad[kind].name}"\n[instances.a]\nfmu = "g"\n',
                f"fmus.g: '{'bad/' + bad[kind].name}'", needle)


def test_relative_fmu_path_resolves_against_the_scenario_folder(tmp_path, capsys, fixture_fmus):
    import shutil

    (tmp_path / "sub").mkdir()
    shutil.copy(fixture_fmus["FixtureGain"], tmp_path / "sub" / "g.fmu")
    p = write(tmp_path / "sub", '[fmus]\ng = "g.fmu"\n[instances.a]\nfmu = "g"\n'
                                '[instances.a.start]\nu = 1.0\n')
    assert main(["check", str(p), "--quiet"]) == 0


def test_unknown_builtin(tmp_path, capsys):
    check_fails(tmp_path, capsys, '[fmus]\np = "builtin:AuvPlnt"\n[instances.a]\nfmu = "p"\n',
                "fmus.p: 'builtin:AuvPlnt' is not a built-in FMU", "did you mean 'AuvPlant'?")


# --- instances and variables -----------------------------------------------------------------


@pytest.mark.parametrize("body,needles", [
    ("[[connections]]\nfrom = 'plnt.x'\nto = 'ctrl.u'\n",
     ("connections[0].from: 'plnt' is not an instance", "did you mean 'plant'?")),
    ("[[connections]]\nfrom = 'plant.x'\nto = 'ctrl.uu'\n",
     ("connections[0].to: 'ctrl.uu' is not a variable of FixtureGain", "did you mean 'u'?")),
    ("[[connections]]\nfrom = 'plant.x'\nto = 'ctrl.u'\n[[connections]]\nfrom = 'ctrl.y'\nto = 'ctrl.u'\n",
     ("connections[1]: input 'ctrl.u' is connected twice (also by connections[0])",
      "remove one")),
    ("[[connections]]\nfrom = 'plant.x'\nto = 'ctrl.y'\n",
     ("connections[0]: output-to-output: 'ctrl.y' is an output of FixtureGain", "connect to an input")),
    ("[[connections]]\nfrom = 'ctrl.u'\nto = 'plant.u'\n",
     ("connections[0]: 'ctrl.u' is an input of FixtureGain; a connection starts at an output",)),
    ("[[connections]]\nfrom = 'ctrl.k'\nto = 'plant.u'\n",
     ("connections[0]: causality mismatch: 'ctrl.k' is a parameter",)),
    ("[[connections]]\nfrom = 'plant.x'\nto = 'ctrl.k'\n",
     ("connections[0]: causality mismatch: 'ctrl.k' is a parameter of FixtureGain, not an input",
      "instances.ctrl.parameters")),
    ("[[connections]]\nfrom = 'ctrl.steps'\nto = 'plant.u'\n",
     ("connections[0]: type mismatch: 'ctrl.steps' is Integer, 'plant.u' is Real",)),
    ("[[connections]]\nfrom = 'ctrl.steps'\nto = 'clk.n_in'\ngain = 2.0\n",
     ("gain/offset need Real variables",)),
    ("[[connections]]\nfrom = 'plant.x'\nto = 'plant.u'\n",
     ("connections[0]: unit mismatch: 'plant.x' is in m, 'plant.u' in m/s", "add gain")),
    ("[instances.ctrl.parameters]\ny = 1.0\n",
     ("instances.ctrl.parameters.y: causality mismatch: 'y' of FixtureGain is an output, "
      "not a parameter",)),
    ("[instances.ctrl.parameters]\nu = 1.0\n",
     ("instances.ctrl.parameters.u:", "is an input", "instances.ctrl.start")),
    ("[instances.ctrl.start]\nk = 1.0\n",
     ("instances.ctrl.start.k: causality mismatch: 'k' of FixtureGain is a parameter, not an input",
      "instances.ctrl.parameters")),
    ("[instances.ctrl.parameters]\nkk = 1.0\n",
     ("instances.ctrl.parameters.kk: 'kk' is not a variable of FixtureGain", "did you mean 'k'?")),
    ("[instances.ctrl.parameters]\nk = 20.0\n",
     ("instances.ctrl.parameters.k: 20.0 is above the declared max 10 of 'k'", "[-10, 10]")),
    ("[instances.plant.parameters]\nx0 = -200\n",
     ("instances.plant.parameters.x0: -200.0 is below the declared min -100 of 'x0' [m]",)),
    ("[instances.ctrl.parameters]\nk = 'big'\n", ("'k' is Real; got str 'big'", "give a number")),
    ("[instances.ctrl.parameters]\nenabled = 1\n", ("'enabled' is Boolean", "true or false")),
    ("[instances.ctrl.parameters]\nmode = 1.5\n", ("'mode' is Integer",)),
    ("[instances.ctrl.parameters]\nlabel = 3\n", ("'label' is a String",)),
    ("[[connect_by_name]]\nfrom = 'plant'\nto = 'clk'\n",
     ("connect_by_name[0]: no output of 'plant' (FixtureIntegrator) has the name of an input of "
      "'clk'",)),
    ("[[connect_by_name]]\nfrom = 'plnt'\nto = 'ctrl'\n",
     ("connect_by_name[0].from: 'plnt' is not an instance", "did you mean 'plant'?")),
])
def test_bad_system(tmp_path, capsys, fixture_fmus, body, needles):
    check_fails(tmp_path, capsys, two(fixture_fmus, body), *needles)


def test_explicit_gain_accepts_a_unit_mismatch_and_unconnected_inputs_warn(tmp_path, capsys,
                                                                          fixture_fmus):
    p = write(tmp_path, two(fixture_fmus, "[[connections]]\nfrom = 'plant.x'\nto = 'plant.u'\n"
                                          "gain = -1.0\n"))
    assert main(["check", str(p)]) == 0
    out, errtxt = capsys.readouterr()
    assert "warning:" in errtxt and "inputs of 'ctrl' left unconnected" in errtxt
    assert "inputs of 'clk' left unconnected (held at their start values): w, n_in" in errtxt
    assert "ok -- 3 instances, 1 connections" in out


def test_valid_values_of_every_type_and_integer_connections(tmp_path, fixture_fmus):
    body = """
        [instances.ctrl.parameters]
        k = 3
        enabled = false
        label = "hello"
        mode = 4.0
        [instances.clk.start]
        w = 2.5
        [[connections]]
        from = "ctrl.steps"
        to = "clk.n_in"
        [[connect_by_name]]
        from = "clk"
        to = "plant"
    """
    system = build_system(load_scenario(write(tmp_path, two(fixture_fmus, body))))
    ctrl = system.instances["ctrl"]
    assert [(s.var.name, s.value) for s in ctrl.parameters] == [
        ("k", 3.0), ("enabled", False), ("label", "hello"), ("mode", 4)]
    assert ctrl.value("k") == 3.0 and ctrl.value("u") == 0.0
    assert ctrl.setting_key("k") == "instances.ctrl.parameters.k"
    refs = [(c.src_ref, c.dst_ref) for c in system.connections]
    assert refs == [("ctrl.steps", "clk.n_in"), ("clk.u", "plant.u")]


def test_by_name_connections_exclude_and_explicit_ones_win(tmp_path, fixture_fmus):
    body = """
        [instances.plant2]
        fmu = "integ"
        [[connect_by_name]]
        from = "clk"
        to = "plant"
        [[connect_by_name]]
        from = "clk"
        to = "ctrl"
        [[connect_by_name]]
        from = "clk"
        to = "plant2"
        [[connections]]
        from = "plant2.x"
        to = "ctrl.u"
    """
    system = build_system(load_scenario(write(tmp_path, two(fixture_fmus, body))))
    refs = [(c.src_ref, c.dst_ref, c.key) for c in system.connections]
    assert refs == [("plant2.x", "ctrl.u", "connections[0]"),
                    ("clk.u", "plant.u", "connect_by_name[0] (u)"),
                    ("clk.u", "plant2.u", "connect_by_name[2] (u)")]
    body2 = body.replace('to = "plant2"', 'to = "plant2"\nexclude = ["u"]')
    with pytest.raises(Exception, match="connect_by_name.2.: no output of 'clk'"):
        build_system(load_scenario(write(tmp_path, two(fixture_fmus, body2))))
    # two by-name sources for one input: connected twice
    body3 = body + '[[connect_by_name]]\nfrom = "clk"\nto = "plant"\n'
    with pytest.raises(Exception, match="'plant.u' is connected twice"):
        build_system(load_scenario(write(tmp_path, two(fixture_fmus, body3))))


def test_feasibility_hook(tmp_path, capsys, fixture_fmus):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    seen = []

    def check(system, inst):
        seen.append(inst.name)
        if inst.value("k") < -1.5:
            raise system.error(inst.setting_key("k"), f"k = {inst.value('k')} is infeasible "
                               "(SPEC §9)", "use k >= -1.5")

    def whole(system):
        system.warn("whole-system check ran")

    add_feasibility_check(check, model="FixtureGain")
    add_feasibility_check(whole)
    try:
        line = check_fails(tmp_path, capsys, p.read_text(),
                           "instances.ctrl.parameters.k: k = -2.0 is infeasible (SPEC §9)",
                           "use k >= -1.5")
        assert seen == ["ctrl"]
        assert main(["check", str(p), "--set", "instances.ctrl.parameters.k=-1.0"]) == 0
        assert "whole-system check ran" in capsys.readouterr().err
        # errors raised for a --set value name the override
        main(["check", str(p), "--set", "instances.ctrl.parameters.k=-3.0"])
        assert "--set instances.ctrl.parameters.k=-3.0 (" in capsys.readouterr().err
    finally:
        remove_feasibility_check(check)
        remove_feasibility_check(whole)


def test_setup_errors_through_a_subprocess(tmp_path, fixture_fmus):
    p = write(tmp_path, two(fixture_fmus, "[[connections]]\nfrom = 'plant.x'\nto = 'ctrl.uu'\n"))
    for cmd in (["check", str(p)], [str(p), "--quiet"]):
        r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", *cmd], cwd=ROOT_DIR,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, r.stderr
        assert "Traceback" not in r.stderr
        errs = [l for l in r.stderr.splitlines() if l.startswith("error:")]
        assert errs == [f"error: {p}: connections[0].to: 'ctrl.uu' is not a variable of "
                        "FixtureGain; did you mean 'u'?"]
    assert not (tmp_path / "runs").exists()   # nothing was run, no run folder
