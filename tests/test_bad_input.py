"""Bad input (issue 7 item 1): property-based scenario files with wrong types, missing and
unknown keys, extreme and non-finite numbers, unknown variables, duplicate and cyclic
connections, and paths that are missing or not FMUs. Every invalid case ends in ONE clear line
(``error: <file>: <key>: ...``) and exit status 2 from ``pppauv_cosim.cli.main``, never a
traceback or a hang; valid-but-extreme cases give a correct run (0) or a named run failure (1).

Deterministic (``derandomize``), no example database, a bounded number of examples each."""
from __future__ import annotations

import contextlib
import copy
import datetime as dt
import io
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim_util import ROOT_DIR, bad_fmus, fixture_fmus  # noqa: F401
from pppauv_cosim.cli import main

SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# ----------------------------------------------------------------------------------------------
# scenario as a dict, written as TOML (every table inline: one `key = value` line per section)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, (dt.datetime, dt.date, dt.time)):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{toml_value(str(k))} = {toml_value(x)}"
                                for k, x in v.items()) + " }"
    raise TypeError(type(v))


def to_toml(d: dict) -> str:
    return "".join(f"{toml_value(str(k))} = {toml_value(v)}\n" for k, v in d.items())


def base(fx, runs) -> dict:
    """The gain/integrator loop of cosim_util.loop_toml, as a dict."""
    return {
        "description": "bad-input base",
        "simulation": {"stop": 1.0, "step": 0.1, "output_interval": 0.1},
        "fmus": {"gain": str(fx["FixtureGain"]), "integ": str(fx["FixtureIntegrator"])},
        "instances": {"ctrl": {"fmu": "gain", "parameters": {"k": -2.0}},
                      "plant": {"fmu": "integ", "parameters": {"x0": 1.0}}},
        "connections": [{"from": "plant.x", "to": "ctrl.u"}, {"from": "ctrl.y", "to": "plant.u"}],
        "outputs": {"directory": str(runs)},
    }


def get_path(d, path):
    for p in path:
        d = d[p]
    return d


def set_path(d, path, value):
    get_path(d, path[:-1])[path[-1]] = value


def del_path(d, path):
    del get_path(d, path[:-1])[path[-1]]


# ----------------------------------------------------------------------------------------------
# running the CLI in this process: stderr captured, an alarm against hangs


class Hang(Exception):
    pass


@contextlib.contextmanager
def no_hang(seconds=60):
    def on_alarm(signum, frame):
        raise Hang(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("bad-input")


def cli(args) -> tuple:
    out, err = io.StringIO(), io.StringIO()
    with no_hang(), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, err.getvalue()


def run_dict(work, d, *extra, cmd=None) -> tuple:
    folder = Path(tempfile.mkdtemp(dir=work))
    p = folder / "scenario.toml"
    d = copy.deepcopy(d)
    if isinstance(d.get("outputs"), dict) and d["outputs"].get("directory") == str(work):
        d["outputs"]["directory"] = str(folder / "runs")     # the base's: one folder per case
    p.write_text(to_toml(d), encoding="utf-8")
    args = ([cmd] if cmd else []) + [p, "-q"] + (["--no-postprocess"] if not cmd else []) + \
        list(extra)
    rc, err = cli(args)
    return rc, err, p


def error_line(rc, err, p) -> str:
    """The one-line setup error: exit 2, no traceback, exactly one `error:` line naming the file,
    nothing else but warnings."""
    assert "Traceback" not in err, err
    assert rc == 2, f"exit {rc}, expected a setup error:\n{err}"
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error: ")]
    assert len(errors) == 1, err
    assert all(ln.startswith(("error: ", "warning: ")) for ln in lines), err
    line = errors[0]
    assert line.startswith(f"error: {p}") or line.startswith("error: --"), line
    assert "internal error" not in line, line
    return line


def clean_outcome(rc, err, p) -> str | None:
    """Valid-but-odd input: a run (0), a named run failure (1) or a setup error (2) -- never a
    traceback or an internal error."""
    assert "Traceback" not in err and "internal error" not in err, err
    assert rc in (0, 1, 2), (rc, err)
    if rc == 2:
        return error_line(rc, err, p)
    if rc == 1:
        fails = [ln for ln in err.splitlines() if "run failed:" in ln]
        assert len(fails) == 1, err
        return fails[0]
    return None


# ----------------------------------------------------------------------------------------------
# 1. wrong types


dates = st.one_of(st.dates(), st.datetimes(), st.times())
small_text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=12)
not_number = st.one_of(small_text, st.booleans(), st.lists(st.integers(-5, 5), max_size=3),
                       st.dictionaries(st.sampled_from("abc"), st.integers(0, 3), max_size=2),
                       dates)
not_int = st.one_of(not_number, st.floats(allow_nan=False, allow_infinity=False).filter(
    lambda x: not float(x).is_integer()))
not_str = st.one_of(st.integers(-10, 10), st.floats(allow_nan=False), st.booleans(),
                    st.lists(small_text, min_size=1, max_size=2),
                    st.dictionaries(st.sampled_from("ab"), st.integers(), min_size=1), dates)
not_str_list = st.one_of(small_text, st.integers(), st.lists(st.integers(), min_size=1,
                                                             max_size=3),
                         st.dictionaries(st.sampled_from("ab"), small_text, min_size=1))
not_table = st.one_of(small_text, st.integers(), st.floats(allow_nan=False), st.booleans(),
                      st.lists(st.integers(), max_size=2), dates)
not_real = st.one_of(small_text, st.booleans(), st.lists(st.floats(-1, 1), min_size=1,
                                                         max_size=2),
                     st.dictionaries(st.sampled_from("ab"), st.integers(), min_size=1), dates)

WRONG = [  # (path, strategy of wrong values)
    (("simulation", "start"), not_number), (("simulation", "stop"), not_number),
    (("simulation", "step"), not_number), (("simulation", "output_interval"), not_number),
    (("simulation", "timeout"), not_number), (("simulation", "step_timeout"), not_number),
    (("simulation", "seed"), not_int), (("simulation", "algorithm"), not_str),
    (("simulation", "order"), not_str_list), (("outputs", "signals"), not_str_list),
    (("outputs", "format"), not_str), (("outputs", "directory"), not_str),
    (("outputs", "interval"), not_number), (("instances", "ctrl", "fmu"), not_str),
    (("instances", "ctrl", "rate"), not_int), (("instances", "ctrl", "parameters"), not_table),
    (("instances", "plant", "start"), not_table),
    (("instances", "plant", "parameters", "x0"), not_real),
    (("instances", "ctrl", "parameters", "k"), not_real),
    (("connections", 0, "from"), not_str), (("connections", 1, "to"), not_str),
    (("connections", 0, "gain"), not_number), (("connections", 1, "offset"), not_number),
    (("fmus", "gain"), not_str), (("description",), not_str), (("simulation",), not_table),
    (("instances",), not_table), (("instances", "ctrl"), not_table),
    (("connections",), st.one_of(small_text, st.integers(), st.dictionaries(
        st.sampled_from("ab"), st.integers(), min_size=1))),
    (("connections", 0), not_table), (("outputs",), not_table), (("fmus",), not_table),
]


@st.composite
def wrong_type_case(draw):
    path, strat = draw(st.sampled_from(WRONG))
    return path, draw(strat)


@settings(max_examples=80, **SETTINGS)
@given(case=wrong_type_case())
def test_wrong_types_are_one_line_setup_errors(work, fixture_fmus, case):
    path, value = case
    d = base(fixture_fmus, work)
    set_path(d, path, value)
    rc, err, p = run_dict(work, d)
    line = error_line(rc, err, p)
    key = ".".join(str(x) if isinstance(x, str) else f"[{x}]" for x in path).replace(".[", "[")
    assert f": {key}" in line, line      # the line names the key that is wrong


# ----------------------------------------------------------------------------------------------
# 2. missing keys


@pytest.mark.parametrize("path,needle", [
    (("instances", "ctrl", "fmu"), "instances.ctrl: missing key 'fmu'"),
    (("connections", 0, "from"), "connections[0]: missing key 'from'"),
    (("connections", 1, "to"), "connections[1]: missing key 'to'"),
    (("fmus", "gain"), "instances.ctrl.fmu: 'gain' is not an entry of [fmus]"),
    (("fmus",), "instances.ctrl.fmu: 'gain' is not an entry of [fmus]"),
    (("instances",), "instances: the scenario has no instances"),
])
def test_missing_keys(work, fixture_fmus, path, needle):
    d = base(fixture_fmus, work)
    del_path(d, path)
    rc, err, p = run_dict(work, d)
    assert needle in error_line(rc, err, p)


# ----------------------------------------------------------------------------------------------
# 3. unknown keys, with a did-you-mean for near misses

KNOWN_TABLES = {  # path of the table -> keys it accepts (as the loader's schema)
    (): ["description", "simulation", "fmus", "instances", "connections", "connect_by_name",
         "formation", "outputs", "metrics", "plots"],
    ("simulation",): ["start", "stop", "step", "algorithm", "output_interval", "seed", "order",
                      "timeout", "step_timeout"],
    ("outputs",): ["signals", "interval", "format", "directory"],
    ("instances", "ctrl"): ["fmu", "rate", "parameters", "start"],
    ("connections", 0): ["from", "to", "gain", "offset"],
}


@st.composite
def typo(draw):
    table = draw(st.sampled_from(sorted(KNOWN_TABLES, key=len)))
    keys = KNOWN_TABLES[table]
    word = draw(st.sampled_from(keys))
    i = draw(st.integers(0, len(word) - 1))
    how = draw(st.sampled_from(["drop", "double", "swap", "upper", "replace", "append"]))
    if how == "drop" and len(word) > 2:
        new = word[:i] + word[i + 1:]
    elif how == "double":
        new = word[:i] + word[i] + word[i:]
    elif how == "swap" and i < len(word) - 1:
        new = word[:i] + word[i + 1] + word[i] + word[i + 2:]
    elif how == "upper":
        new = word.upper()
    elif how == "replace":
        new = word[:i] + draw(st.sampled_from("xqz")) + word[i + 1:]
    else:
        new = word + draw(st.sampled_from(["s", "_", "x", "2"]))
    if new in keys or new == word:
        new = word + "_x"
    return table, word, new


@settings(max_examples=60, **SETTINGS)
@given(case=typo())
def test_unknown_keys_name_the_key_and_suggest_the_known_one(work, fixture_fmus, case):
    table, word, new = case
    d = base(fixture_fmus, work)
    t = get_path(d, table) if table else d
    t[new] = copy.deepcopy(t.get(word, 1.0))
    if word in t and word not in ("fmu", "from", "to", "directory") and table:
        del t[word]
    rc, err, p = run_dict(work, d)
    line = error_line(rc, err, p)
    key = ".".join([str(x) if isinstance(x, str) else f"[{x}]" for x in table] + [new]) \
        .replace(".[", "[")
    assert f": {key}: unknown" in line, line
    # a near miss is suggested; otherwise the known keys are listed (the intended one among them)
    assert f"did you mean '{word}'?" in line or ("known " in line and word in line), line


@settings(max_examples=25, **SETTINGS)
@given(name=st.text("abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=15),
       where=st.sampled_from([(), ("simulation",), ("outputs",), ("instances", "plant"),
                              ("connections", 1)]))
def test_any_unknown_key_is_a_setup_error(work, fixture_fmus, name, where):
    d = base(fixture_fmus, work)
    known = KNOWN_TABLES.get(where, KNOWN_TABLES[("instances", "ctrl")])
    if name in known:
        name = name + "_unknown"
    (get_path(d, where) if where else d)[name] = 1
    rc, err, p = run_dict(work, d)
    assert "unknown" in error_line(rc, err, p)


# ----------------------------------------------------------------------------------------------
# 4. extreme and non-finite numbers

NONFINITE = [math.inf, -math.inf, math.nan]
EXTREME = [1e308, -1e308, 1.7976931348623157e308, 5e-324, -5e-324, 0.0, -0.0, -1.0, 1e-300,
           1e300, 2 ** 63 - 1, -(2 ** 63), 0, 2 ** 31, 1e15]
NUMBER_KEYS = [("simulation", "start"), ("simulation", "stop"), ("simulation", "step"),
               ("simulation", "output_interval"), ("simulation", "timeout"),
               ("simulation", "step_timeout"), ("outputs", "interval"),
               ("connections", 0, "gain"), ("connections", 1, "offset"),
               ("instances", "ctrl", "parameters", "k"), ("instances", "plant", "parameters", "x0"),
               ("instances", "ctrl", "start", "u"), ("simulation", "seed"),
               ("instances", "ctrl", "rate")]


@settings(max_examples=40, **SETTINGS)
@given(path=st.sampled_from(NUMBER_KEYS), value=st.sampled_from(NONFINITE))
def test_non_finite_numbers_are_refused(work, fixture_fmus, path, value):
    d = base(fixture_fmus, work)
    get_path(d, path[:-1]) if path[-2] != "start" else d["instances"]["ctrl"].setdefault(
        "start", {})
    set_path(d, path, value)
    rc, err, p = run_dict(work, d)
    line = error_line(rc, err, p)
    assert any(w in line for w in ("finite", "expected an integer", "nan", "inf")), line


@settings(max_examples=70, **SETTINGS)
@given(path=st.sampled_from(NUMBER_KEYS), value=st.sampled_from(EXTREME))
def test_extreme_numbers_give_a_run_or_a_named_error(work, fixture_fmus, path, value):
    d = base(fixture_fmus, work)
    if path[-2] == "start":
        d["instances"]["ctrl"]["start"] = {}
    set_path(d, path, value)
    rc, err, p = run_dict(work, d)
    line = clean_outcome(rc, err, p)
    if rc == 2:
        assert ".".join(str(x) for x in path if isinstance(x, str)).split(".")[0] in line
    if rc == 1:      # a run failure names the block, or the limit that stopped it
        assert any(w in line for w in ("non-finite", "timeout", "step_timeout")), line


# ----------------------------------------------------------------------------------------------
# 5. unknown variables and instances

ident = st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=8)


@settings(max_examples=40, **SETTINGS)
@given(name=ident, where=st.sampled_from(["from_var", "to_var", "from_inst", "to_inst",
                                           "parameter", "start", "order", "by_name"]))
def test_unknown_variables_and_instances(work, fixture_fmus, name, where):
    d = base(fixture_fmus, work)
    known = {"u", "y", "k", "x", "x0", "steps", "enabled", "mode", "label", "ctrl", "plant"}
    if name in known:
        name += "_zz"
    if where == "from_var":
        d["connections"][0]["from"] = f"plant.{name}"
    elif where == "to_var":
        d["connections"][1]["to"] = f"plant.{name}"
    elif where == "from_inst":
        d["connections"][0]["from"] = f"{name}.x"
    elif where == "to_inst":
        d["connections"][1]["to"] = f"{name}.u"
    elif where == "parameter":
        d["instances"]["ctrl"]["parameters"][name] = 1.0
    elif where == "start":
        d["instances"]["plant"]["start"] = {name: 1.0}
    elif where == "order":
        d["simulation"]["order"] = ["ctrl", name]
    else:
        d["connect_by_name"] = [{"from": name, "to": "plant"}]
    rc, err, p = run_dict(work, d)
    line = error_line(rc, err, p)
    assert name in line, line


def test_near_miss_variable_names_get_a_suggestion(work, fixture_fmus):
    d = base(fixture_fmus, work)
    d["connections"][0]["to"] = "ctrl.uu"
    rc, err, p = run_dict(work, d)
    assert "'ctrl.uu' is not a variable of FixtureGain; did you mean 'u'?" in error_line(rc, err, p)
    d = base(fixture_fmus, work)
    d["instances"]["plant"]["parameters"] = {"xo": 1.0}
    rc, err, p = run_dict(work, d)
    assert "did you mean 'x0'?" in error_line(rc, err, p)


def test_unknown_requested_signal_is_a_warning_not_an_error(work, fixture_fmus):
    d = base(fixture_fmus, work)
    d["outputs"]["signals"] = ["plant.x", "plant.nope"]
    rc, err, p = run_dict(work, d)
    assert rc == 0 and "requested signal 'plant.nope' does not exist" in err


# ----------------------------------------------------------------------------------------------
# 6. duplicate and cyclic connections


@pytest.mark.parametrize("extra,needle", [
    ([{"from": "plant.x", "to": "ctrl.u"}], "input 'ctrl.u' is connected twice"),
    ([{"from": "ctrl.y", "to": "ctrl.u", "gain": 1.0}], "input 'ctrl.u' is connected twice"),
    ([{"from": "ctrl.y", "to": "plant.u", "gain": 2.0}], "input 'plant.u' is connected twice"),
])
def test_duplicate_connections(work, fixture_fmus, extra, needle):
    d = base(fixture_fmus, work)
    d["connections"] += extra
    rc, err, p = run_dict(work, d)
    assert needle in error_line(rc, err, p)


def test_duplicate_connect_by_name(work, fixture_fmus):
    d = base(fixture_fmus, work)
    d["fmus"]["clock"] = str(fixture_fmus["FixtureClock"])
    d["instances"]["clk"] = {"fmu": "clock"}
    d["connections"] = [{"from": "plant.x", "to": "ctrl.u"}]
    d["connect_by_name"] = [{"from": "clk", "to": "plant"}, {"from": "clk", "to": "plant"}]
    rc, err, p = run_dict(work, d)
    assert "'plant.u' is connected twice" in error_line(rc, err, p)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_cyclic_connections_are_cut_with_a_warning_and_run(work, fixture_fmus, algorithm):
    """A loop of direct-feedthrough blocks (an algebraic loop: ctrl -> ctrl2 -> ctrl) is not an
    error in co-simulation: it is cut at one link (read from the start of the step, as Jacobi
    does everywhere) with a one-line warning naming the cut, and the run is correct."""
    d = base(fixture_fmus, work)
    d["simulation"]["algorithm"] = algorithm
    d["instances"]["ctrl2"] = {"fmu": "gain", "parameters": {"k": 0.5}}
    d["connections"] = [{"from": "ctrl.y", "to": "ctrl2.u", "gain": 1.0},
                        {"from": "ctrl2.y", "to": "ctrl.u", "gain": 1.0},
                        {"from": "ctrl.y", "to": "plant.u"}]
    d["instances"]["ctrl"]["start"] = {}
    rc, err, p = run_dict(work, d)
    assert rc == 0, err
    if algorithm == "gauss-seidel":
        cut = [ln for ln in err.splitlines() if "form a loop; it is cut at" in ln]
        assert len(cut) == 1 and "ctrl2.y -> ctrl.u" in cut[0]


# ----------------------------------------------------------------------------------------------
# 7. paths that are missing or not FMUs


def _extra_bad(folder: Path, good: Path) -> dict:
    p = bad_fmus(folder, good)
    p["empty"] = folder / "empty.fmu"
    p["empty"].write_bytes(b"")
    p["dir"] = folder / "dir.fmu"
    p["dir"].mkdir(exist_ok=True)

    def variant(name, edit_md=None, edit_bin=None):
        out = folder / f"{name}.fmu"
        with zipfile.ZipFile(good) as src, zipfile.ZipFile(out, "w") as dst:
            for info in src.infolist():
                data = src.read(info.filename)
                if info.filename == "modelDescription.xml" and edit_md:
                    data = edit_md(data)
                if info.filename.startswith("binaries/linux64/") and edit_bin:
                    data = edit_bin(data)
                dst.writestr(info.filename, data)
        p[name] = out

    variant("badxml", edit_md=lambda b: b"<fmiModelDescription <<< not xml")
    variant("emptyxml", edit_md=lambda b: b"   ")
    variant("fmi1", edit_md=lambda b: b.replace(b'fmiVersion="2.0"', b'fmiVersion="1.0"'))
    # FMI 3.0 FMUs are read (docs/fmi3.md); an FMI 2.0 description labelled 3.0 is broken XML
    variant("fmi3", edit_md=lambda b: b.replace(b'fmiVersion="2.0"', b'fmiVersion="3.0"'))
    variant("me_only", edit_md=lambda b: b.replace(b"<CoSimulation", b"<ModelExchange"))
    variant("garbage_so", edit_bin=lambda b: b"this is not a shared library" * 10)
    variant("elf32", edit_bin=lambda b: b[:4] + b"\x01" + b[5:])
    variant("exe", edit_bin=lambda b: b[:16] + b"\x02\x00" + b[18:])
    loop = folder / "loop.fmu"
    if not loop.is_symlink():
        os.symlink(loop, loop)
    p["symlink_loop"] = loop
    p["too_long"] = folder / ("x" * 300 + ".fmu")
    p["missing"] = folder / "missing.fmu"
    return p


BAD_PATHS = {
    "missing": "not found", "notzip": "not a zip archive", "nomd": "no modelDescription.xml",
    "corrupt": "corrupt zip archive", "nobinary": "no binary for this platform",
    "empty": "not a zip archive", "dir": "is a directory", "badxml": "cannot read modelDescription",
    "emptyxml": "empty modelDescription.xml", "fmi1": "FMI 1.0 FMU; pppauv-cosim runs FMI 2.0 and FMI 3.0",
    "fmi3": "cannot read modelDescription.xml",
    "me_only": "no CoSimulation interface", "garbage_so": "not an ELF file",
    "elf32": "32-bit", "exe": "not a shared object", "symlink_loop": "symbolic link to nothing",
    "too_long": "cannot open",
}


@pytest.mark.parametrize("kind", sorted(BAD_PATHS))
def test_paths_that_are_missing_or_not_fmus(work, fixture_fmus, kind):
    bad = _extra_bad(work / "badfmus", fixture_fmus["FixtureGain"])
    d = base(fixture_fmus, work)
    d["fmus"]["gain"] = str(bad[kind])
    rc, err, p = run_dict(work, d)
    line = error_line(rc, err, p)
    assert ": fmus.gain: " in line and BAD_PATHS[kind] in line, line
    assert len(line) < 600, line


@pytest.mark.parametrize("args,needle", [
    (["{dir}"], "is a directory, not a scenario file"),
    (["{dir}/nothere.toml"], "scenario file not found"),
    (["{dir}/latin1.toml"], "not UTF-8 text"),
    (["{dir}/x" + "y" * 300 + ".toml"], "cannot read"),
    (["{ok}", "--out", "{dir}/" + "z" * 300], "--out: cannot use"),
    (["{ok}", "--out", "{ok}"], "--out: "),
    (["{ok}", "--set", "simulation"], "is not of the form key=value"),
    (["{ok}", "--set", "simulation.stop.x=1"], "is a value, not a table"),
    (["{ok}", "--set", "connections.7.to=1"], "there are only 2 entries"),
    (["{ok}", "--stop", "nan"], "simulation.stop: must be finite"),
])
def test_bad_files_and_arguments(work, fixture_fmus, args, needle):
    folder = Path(tempfile.mkdtemp(dir=work))
    (folder / "latin1.toml").write_bytes("description = 'caf\xe9'\n".encode("latin-1"))
    ok = folder / "ok.toml"
    ok.write_text(to_toml(base(fixture_fmus, folder / "runs")))
    args = [a.format(dir=folder, ok=ok) for a in args]
    rc, err = cli(args + ["-q"])
    assert rc == 2 and "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert len(lines) == 1 and needle in lines[0], err


# ----------------------------------------------------------------------------------------------
# fuzz: arbitrary text as a scenario file, arbitrary --set overrides


@settings(max_examples=50, **SETTINGS)
@given(text=st.one_of(st.text(max_size=200),
                      st.lists(st.sampled_from(["[simulation]", "[[connections]]", "stop = 1",
                                                "step = 0", "[fmus]", 'g = "x.fmu"', "=",
                                                "[instances.a]", 'fmu = "g"', "a.b.c = 1",
                                                "[outputs]", "nan", "x = [1, {}]", '"', "\\"]),
                               max_size=12).map("\n".join)))
def test_any_text_as_a_scenario_file_is_a_setup_error(work, text):
    folder = Path(tempfile.mkdtemp(dir=work))
    p = folder / "fuzz.toml"
    p.write_text(text, encoding="utf-8")
    rc, err = cli(["check", p, "-q"])
    error_line(rc, err, p)


override_key = st.lists(st.sampled_from(["simulation", "stop", "step", "instances", "ctrl",
                                         "parameters", "k", "connections", "0", "1", "5", "from",
                                         "gain", "outputs", "signals", "fmus", "gain", "x", ""]),
                        min_size=1, max_size=4).map(".".join)
override_value = st.sampled_from(["1", "-1", "0", "nan", "inf", "'x'", "[1, 2]", "{ a = 1 }",
                                  "true", "1e308", "plant.x", "", "[", "1979-05-27", '"ctrl.u"'])


@settings(max_examples=60, **SETTINGS)
@given(key=override_key, value=override_value)
def test_any_override_gives_a_clean_answer(work, fixture_fmus, key, value):
    d = base(fixture_fmus, work)
    rc, err, p = run_dict(work, d, "--set", f"{key}={value}", cmd="check")
    assert "Traceback" not in err and "internal error" not in err, err
    assert rc in (0, 2), err
    if rc == 2:
        error_line(rc, err, p)


# ----------------------------------------------------------------------------------------------
# the same through the real command line: stderr has no traceback


@pytest.mark.parametrize("mutate", [
    lambda d: d["simulation"].update(step=math.nan),
    lambda d: d["instances"]["ctrl"].update(fmuu="gain"),
    lambda d: d["connections"].append({"from": "plant.x", "to": "ctrl.u"}),
    lambda d: d["fmus"].update(gain="/nonexistent/g.fmu"),
    lambda d: d["simulation"].update(stop=dt.date(2024, 1, 1)),
])
def test_through_a_subprocess_no_traceback(work, fixture_fmus, mutate):
    d = base(fixture_fmus, work)
    mutate(d)
    folder = Path(tempfile.mkdtemp(dir=work))
    p = folder / "s.toml"
    d["outputs"]["directory"] = str(folder / "runs")
    p.write_text(to_toml(d))
    r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", str(p), "-q"], cwd=ROOT_DIR,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert len([ln for ln in r.stderr.splitlines() if ln.startswith("error: ")]) == 1, r.stderr
    assert not (folder / "runs").exists()
