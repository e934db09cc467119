"""The JSON Schema of a scenario file, generated from the key tables that
:func:`~pppauv_cosim.setup.scenario.load_scenario` checks against (:data:`.scenario.SIMULATION`,
``INSTANCE``, ``CONNECTION``, ``CONNECT_BY_NAME``, ``FORMATION``, ``LINK``, ``OUTPUTS``, ``TOP``):
their types, defaults, descriptions and allowed values. ``pppauv-cosim schema`` prints it; the
shipped scenarios name it in a ``#:schema`` comment for TOML editors (Taplo, Even Better TOML).

The schema checks the keys and value types of the sections it knows; sections whose keys belong
to other tables (``[metrics]``, ``[plots]``, ``[sweep]``, ``[[events]]``, FMU ``parameters``) are
checked by load_scenario and the setup phase, the schema only requires them to be tables.

May import: setup.scenario, the standard library.
"""
from __future__ import annotations

import json
import math

from . import scenario as S

SCHEMA_ID = "https://pppauv-cosim.invalid/scenario.schema.json"
SCHEMA_FILE = "scenario.schema.json"

_NUMBER = {"type": "number"}


def _kind(kind: str) -> dict:
    return {
        "number": dict(_NUMBER),
        "int": {"type": "integer"},
        "str": {"type": "string"},
        "bool": {"type": "boolean"},
        "str_list": {"type": "array", "items": {"type": "string"}},
        "int_list": {"type": "array", "items": {"type": "integer"}},
        "table": {"type": "object"},
        "params": {"type": "object"},
        "ranges": {"type": "object", "additionalProperties": {
            "type": "array", "items": _NUMBER, "minItems": 2, "maxItems": 2}},
        "number_or_list": {"anyOf": [_NUMBER, {"type": "array", "items": _NUMBER}]},
    }[kind]


def _json_default(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _field(f: S.Field) -> dict:
    out = _kind(f.kind)
    if f.doc:
        out["description"] = f.doc
    if f.choices:
        out["enum"] = list(f.choices)
    d = _json_default(f.default)
    if d is not None:
        out["default"] = d
    return out


def _table(fields: dict, description: str, required=(), extra=None) -> dict:
    props = {k: _field(f) for k, f in fields.items()}
    props.update(extra or {})
    out = {"type": "object", "description": description, "properties": props,
           "additionalProperties": False}
    if required:
        out["required"] = list(required)
    return out


def scenario_schema() -> dict:
    """The JSON Schema (draft 2020-12) of a scenario file."""
    link = _table(S.LINK, "[formation.link]: the acoustic link of leader_state mode")
    formation = _table(S.FORMATION, "[formation]: a leader and followers expanded into "
                       "instances and connections", extra={"link": link})
    props = {
        "description": {"type": "string", "description": "one line: what the scenario is"},
        "simulation": _table(S.SIMULATION, "[simulation]: time grid and master algorithm"),
        "fmus": {"type": "object", "description": "[fmus]: name -> FMU file path (relative to "
                 "the scenario) or 'builtin:NAME'", "additionalProperties": {"type": "string"}},
        "instances": {"type": "object", "description": "[instances.NAME]: one FMU instance each",
                      "additionalProperties": _table(S.INSTANCE, "an FMU instance",
                                                     required=("fmu",))},
        "connections": {"type": "array", "description": "[[connections]]: output -> input",
                        "items": _table(S.CONNECTION, "a connection", required=("from", "to"))},
        "connect_by_name": {"type": "array", "description": "[[connect_by_name]]: every output "
                            "of one instance to the input of the same name of another",
                            "items": _table(S.CONNECT_BY_NAME, "a by-name connection",
                                            required=("from", "to"))},
        "formation": formation,
        "outputs": _table(S.OUTPUTS, "[outputs]: what is recorded and where"),
        "metrics": {"type": "object", "description": "[metrics]: settings of the metrics"},
        "plots": {"type": "object", "description": "[plots]: settings of the figures"},
        "sweep": {"type": "object", "description": "[sweep]: a campaign (pppauv-cosim sweep)"},
        "events": {"type": "array", "description": "[[events]]: timed changes of inputs and "
                   "parameters", "items": {"type": "object"}},
    }
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "$id": SCHEMA_ID,
            "title": "pppauv-cosim scenario", "type": "object", "properties": props,
            "additionalProperties": False}


def schema_json() -> str:
    return json.dumps(scenario_schema(), indent=2, ensure_ascii=False) + "\n"
