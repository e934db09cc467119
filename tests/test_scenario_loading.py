"""Scenario TOML loading: schema, defaults, types, did-you-mean, --set overrides (no FMU opened)."""
import math

import pytest

from cosim_util import write
from pppauv_cosim.errors import ScenarioError
from pppauv_cosim.setup.scenario import DEFAULTS, load_scenario, parse_override

MINIMAL = """
[fmus]
g = "g.fmu"
[instances.a]
fmu = "g"
"""


def err(tmp_path, text, overrides=None) -> str:
    p = write(tmp_path, text)
    with pytest.raises(ScenarioError) as ei:
        load_scenario(p, overrides)
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(str(p)), msg
    return msg


def test_defaults_are_applied(tmp_path):
    sc = load_scenario(write(tmp_path, MINIMAL))
    s = sc.simulation
    assert (s.start, s.stop, s.step, s.algorithm, s.seed) == (0.0, 1500.0, 0.01, "gauss-seidel", 1)
    assert s.output_interval == 0.1 and s.record_every == 10
    assert s.n_steps == 150000
    assert sc.outputs == {"signals": ["*"], "interval": 0.1, "format": "csv", "directory": "runs"}
    assert sc.instances["a"].rate == 1 and sc.instances["a"].parameters == {}
    assert DEFAULTS["simulation"]["step"] == 0.01
    assert sc.stem == "scenario"


def test_toml_syntax_error_names_the_line(tmp_path):
    msg = err(tmp_path, "[simulation]\nstop = 10\nstep = = 0.1\n")
    assert "TOML syntax error" in msg and "line 3" in msg


def test_missing_file():
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load_scenario("/nonexistent/x.toml")


@pytest.mark.parametrize("text,key,suggest", [
    ("[simulaton]\nstop = 1\n", "simulaton", "simulation"),
    ("[simulation]\nstpo = 1\n" + MINIMAL, "simulation.stpo", "stop"),
    ("[outputs]\nsignal = ['*']\n" + MINIMAL, "outputs.signal", "signals"),
    (MINIMAL + "parameter = { k = 1 }\n", "instances.a.parameter", "parameters"),
    (MINIMAL + "[[connections]]\nfrom = 'a.y'\nto = 'a.u'\ngian = 2.0\n", "connections[0].gian",
     "gain"),
    ("[formation]\nfolowers = 2\n", "formation.folowers", "followers"),
])
def test_unknown_key_did_you_mean(tmp_path, text, key, suggest):
    msg = err(tmp_path, text)
    assert f": {key}: unknown" in msg and f"did you mean '{suggest}'?" in msg


@pytest.mark.parametrize("text,key,what", [
    ("[simulation]\nstop = '200s'\n", "simulation.stop", "expected a number"),
    ("[simulation]\nseed = 1.5\n", "simulation.seed", "expected an integer"),
    ("[simulation]\nalgorithm = 'gauss_seidel'\n", "simulation.algorithm", "did you mean 'gauss-seidel'"),
    ("[simulation]\nalgorithm = 3\n", "simulation.algorithm", "expected a string"),
    ("[simulation]\norder = 'a'\n", "simulation.order", "expected an array of strings"),
    ("[outputs]\nformat = 'xlsx'\n", "outputs.format", "is not one of"),
    ("simulation = 3\n", "simulation", "expected a table"),
    ("[simulation]\nstop = nan\n", "simulation.stop", "must be finite"),
    ("[simulation]\nstop = inf\n", "simulation.stop", "must be finite"),
    (MINIMAL + "rate = 'fast'\n", "instances.a.rate", "expected an integer"),
    (MINIMAL + "parameters = { k = [1, 2] }\n", "instances.a.parameters.k", "arrays are not FMI"),
    (MINIMAL + "parameters = { k = nan }\n", "instances.a.parameters.k", "must be finite"),
    ("[fmus]\ng = 3\n", "fmus.g", "expected a path"),
    ("[formation]\ninitial_ranges = { x = [3, 1] }\n", "formation.initial_ranges.x", "lower bound"),
    ("[formation]\ninitial_ranges = { xx = [0, 1] }\n", "formation.initial_ranges.xx", "not a state"),
])
def test_wrong_types(tmp_path, text, key, what):
    msg = err(tmp_path, text)
    assert f": {key}: " in msg and what in msg, msg


@pytest.mark.parametrize("sim,key,what", [
    ("step = 0.0", "simulation.step", "must be > 0"),
    ("step = -0.1", "simulation.step", "must be > 0"),
    ("stop = 0.0", "simulation.stop", "must be > start"),
    ("start = 5.0\nstop = 1.0", "simulation.stop", "must be > start"),
    ("stop = 1.0\nstep = 2.0", "simulation.step", "longer than the run"),
    ("stop = 1e6\nstep = 1e-6", "simulation.step", "steps (limit"),
    ("step = 0.1\noutput_interval = 0.01", "simulation.output_interval", "shorter than the step"),
    ("output_interval = 0.0", "simulation.output_interval", "must be > 0"),
    ("seed = -1", "simulation.seed", "must be >= 0"),
    ("order = ['a', 'b']", "simulation.order[1]", "'b' is not an instance"),
    ("order = []", "simulation.order", "does not list 'a'"),
])
def test_simulation_nonsense(tmp_path, sim, key, what):
    msg = err(tmp_path, f"[simulation]\n{sim}\n" + MINIMAL)
    assert f": {key}: " in msg and what in msg, msg


def test_not_a_multiple_warns(tmp_path):
    sc = load_scenario(write(tmp_path, "[simulation]\nstop = 1.05\nstep = 0.1\n"
                                       "output_interval = 0.25\n" + MINIMAL))
    assert sc.simulation.n_steps == 10
    assert any("not a multiple of step" in w and "ends at" in w for w in sc.warnings)
    assert any("recording every 2 steps" in w for w in sc.warnings)


def test_unknown_fmu_and_missing_fmu_key(tmp_path):
    msg = err(tmp_path, "[fmus]\nplant = 'p.fmu'\n[instances.a]\nfmu = 'plnt'\n")
    assert "instances.a.fmu" in msg and "did you mean 'plant'" in msg
    msg = err(tmp_path, "[fmus]\nplant = 'p.fmu'\n[instances.a]\nrate = 2\n")
    assert "instances.a: missing key 'fmu'" in msg
    msg = err(tmp_path, "[fmus]\nplant = 'p.fmu'\n")
    assert "no instances" in msg


def test_connection_form(tmp_path):
    msg = err(tmp_path, MINIMAL + "[[connections]]\nfrom = 'a'\nto = 'a.u'\n")
    assert "connections[0].from" in msg and "instance.variable" in msg
    msg = err(tmp_path, MINIMAL + "[[connections]]\nfrom = 'a.y'\n")
    assert "connections[0]: missing key 'to'" in msg
    msg = err(tmp_path, "connections = 3\n" + MINIMAL)
    assert ": connections: expected an array of tables" in msg


def test_rate_must_be_positive(tmp_path):
    msg = err(tmp_path, MINIMAL + "rate = 0\n")
    assert "instances.a.rate" in msg and ">= 1" in msg


def test_instance_name_without_dots(tmp_path):
    msg = err(tmp_path, "[fmus]\ng = 'g.fmu'\n[instances.\"a.b\"]\nfmu = 'g'\n")
    assert "without dots" in msg


# --- overrides -------------------------------------------------------------------------------


def test_parse_override_values():
    assert parse_override("simulation.stop=200") == (["simulation", "stop"], 200)
    assert parse_override("simulation.algorithm=jacobi") == (["simulation", "algorithm"], "jacobi")
    assert parse_override("simulation.algorithm='jacobi'") == (["simulation", "algorithm"], "jacobi")
    assert parse_override("outputs.signals=['a.*', 'b.x']")[1] == ["a.*", "b.x"]
    assert parse_override("instances.a.parameters.k = -2.5")[1] == -2.5
    assert parse_override("x.flag=true")[1] is True
    with pytest.raises(ScenarioError, match="key=value"):
        parse_override("simulation.stop")
    with pytest.raises(ScenarioError, match="dotted key"):
        parse_override("simulation..stop=1")


def test_overrides_apply_and_create_tables(tmp_path):
    p = write(tmp_path, MINIMAL + "[[connections]]\nfrom = 'a.y'\nto = 'a.u'\n")
    sc = load_scenario(p, ["simulation.stop=200", "simulation.algorithm=jacobi",
                           "instances.a.parameters.k=3.5", "connections.0.gain=2.0",
                           "instances.b.fmu=g"])
    assert sc.simulation.stop == 200.0 and sc.simulation.algorithm == "jacobi"
    assert sc.instances["a"].parameters == {"k": 3.5}
    assert sc.connections[0].gain == 2.0 and sc.connections[0].has_gain
    assert "b" in sc.instances
    assert sc.resolved()["overrides"][0] == "simulation.stop=200"


def test_override_errors_name_the_override(tmp_path):
    p = write(tmp_path, MINIMAL)
    with pytest.raises(ScenarioError) as ei:
        load_scenario(p, ["simulation.stpo=200"])
    msg = str(ei.value)
    assert msg.startswith("--set simulation.stpo=200 (")         # the override, not the file
    assert msg.endswith("did you mean 'stop'? (--set simulation.stop=200)")
    with pytest.raises(ScenarioError) as ei:
        load_scenario(p, ["simulation.stop=abc"])
    msg = str(ei.value)
    assert msg.startswith("--set simulation.stop=abc (") and "expected a number" in msg
    assert msg.endswith("write e.g. --set simulation.stop=1500.0")    # a --set fix, not TOML
    with pytest.raises(ScenarioError, match="only 0 entries"):
        load_scenario(write(tmp_path, "connections = []\n" + MINIMAL), ["connections.0.gain=2"])
    with pytest.raises(ScenarioError, match="expected a number"):
        load_scenario(p, ["simulation.stop=abc"])


def test_dict_source():
    sc = load_scenario({"fmus": {"g": "g.fmu"}, "instances": {"a": {"fmu": "g"}},
                        "simulation": {"stop": 2.0, "step": 0.5}})
    assert sc.file == "<dict>" and sc.simulation.n_steps == 4
    with pytest.raises(ScenarioError) as ei:
        load_scenario({"simulation": {"stop": "x"}})
    assert str(ei.value).startswith("<dict>: simulation.stop:")


def test_output_interval_from_outputs_section(tmp_path):
    sc = load_scenario(write(tmp_path, "[simulation]\nstep = 0.01\n[outputs]\ninterval = 0.5\n"
                                       + MINIMAL))
    assert sc.simulation.output_interval == 0.5 and sc.simulation.record_every == 50
    sc = load_scenario(write(tmp_path, "[simulation]\nstep = 0.2\n" + MINIMAL))
    assert sc.simulation.output_interval == 0.2   # default max(0.1, step)
    assert math.isclose(sc.simulation.step * sc.simulation.record_every, 0.2)


def test_metrics_and_plots_sections(tmp_path):
    sc = load_scenario(write(tmp_path, "[metrics]\ntol_position = 0.05\n[plots]\ndpi = 50\n"
                                       + MINIMAL))
    assert sc.metrics == {"tol_position": 0.05} and sc.plots == {"dpi": 50}
    assert sc.resolved()["metrics"] == {"tol_position": 0.05}
    msg = err(tmp_path, "[metrics]\ntol_positon = 0.05\n" + MINIMAL)
    assert "metrics.tol_positon: unknown key" in msg and "did you mean 'tol_position'?" in msg
