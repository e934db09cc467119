"""The scenario JSON Schema, generated from load_scenario's key tables: `pppauv-cosim schema`,
the shipped copy the scenarios' #:schema comment names, every shipped scenario valid against it,
and typos rejected by the schema as by load_scenario."""
from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path

import jsonschema
import pytest

from pppauv_cosim.cli import main
from pppauv_cosim.errors import ScenarioError
from pppauv_cosim.fmus.sources import scenarios_dir
from pppauv_cosim.setup import scenario as S
from pppauv_cosim.setup.schema import SCHEMA_FILE, scenario_schema, schema_json

SCENARIOS = sorted(scenarios_dir().glob("*.toml"))


@pytest.fixture(scope="module")
def validator():
    schema = scenario_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_schema_command_prints_the_schema(capsys):
    assert main(["schema"]) == 0
    assert json.loads(capsys.readouterr().out) == scenario_schema()


def test_schema_follows_the_key_tables():
    schema = scenario_schema()
    props = schema["properties"]
    assert set(props) == set(S.TOP)
    sim = props["simulation"]["properties"]
    assert set(sim) == set(S.SIMULATION)
    assert sim["algorithm"]["enum"] == list(S.SIMULATION["algorithm"].choices)
    assert sim["stop"] == {"type": "number", "description": S.SIMULATION["stop"].doc,
                           "default": S.SIMULATION["stop"].default}
    assert set(props["formation"]["properties"]) == set(S.FORMATION)
    assert set(props["formation"]["properties"]["link"]["properties"]) == set(S.LINK)


def test_the_shipped_schema_file_is_the_generated_one():
    assert (scenarios_dir() / SCHEMA_FILE).read_text(encoding="utf-8") == schema_json(), \
        "regenerate it: pppauv-cosim schema > scenarios/scenario.schema.json"


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_every_shipped_scenario_is_valid_and_names_the_schema(path, validator):
    text = path.read_text(encoding="utf-8")
    assert text.splitlines()[0] == f"#:schema ./{SCHEMA_FILE}"     # Taplo / Even Better TOML
    validator.validate(tomllib.loads(text))


@pytest.mark.parametrize("where, key", [((), "simulaton"), (("simulation",), "stpo"),
                                        (("formation",), "folowers"),
                                        (("outputs",), "fromat")])
def test_a_typo_is_rejected_by_the_schema_and_by_load_scenario(validator, where, key):
    data = tomllib.loads((scenarios_dir() / "formation.toml").read_text(encoding="utf-8"))
    bad = copy.deepcopy(data)
    t = bad
    for w in where:
        t = t[w]
    t[key] = 1
    errors = list(validator.iter_errors(bad))
    assert errors and any(key in e.message for e in errors)
    with pytest.raises(ScenarioError, match="unknown (top-level )?key"):
        S.load_scenario(bad)


def test_a_wrong_type_or_value_is_rejected(validator):
    data = tomllib.loads((scenarios_dir() / "formation.toml").read_text(encoding="utf-8"))
    for section, key, value in [("simulation", "stop", "long"), ("simulation", "algorithm",
                                                                   "euler"),
                                ("formation", "followers", 2.5)]:
        bad = copy.deepcopy(data)
        bad[section][key] = value
        assert list(validator.iter_errors(bad)), (section, key, value)
        with pytest.raises(ScenarioError):
            S.load_scenario(bad)


def test_init_copies_the_schema_beside_the_scenarios(tmp_path):
    assert main(["init", str(tmp_path / "mine")]) == 0
    assert (tmp_path / "mine" / SCHEMA_FILE).read_text(encoding="utf-8") == schema_json()
